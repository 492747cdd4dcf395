# herdsim: two commands do all the set-up on a fresh Debian machine with Python 3.
#   make fly    - the main job: a 50-drone MuJoCo flight with metrics, plots and a video
#   make test   - the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= results

.PHONY: fly test test-all repro perf soak lint system-deps clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,rl,ray]"
	touch $(STAMP)

# Mesa's EGL and OSMesa for offscreen rendering without a GPU (skipped when already present or not root).
system-deps:
	@if ! ldconfig -p | grep -q libOSMesa || ! ldconfig -p | grep -q libEGL_mesa; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
	      libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6; \
	  else echo "install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6 (sudo apt-get install ...)"; fi; \
	fi

fly: system-deps $(STAMP)
	$(BIN)/herdsim fly --drones 50 --controller shepherding --seconds 120 --out $(OUT)/fly --video $(OUT)/fly/swarm.mp4

test: system-deps $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

test-all: system-deps $(STAMP)
	$(BIN)/python -m pytest -q

repro: $(STAMP)
	$(BIN)/herdsim repro --out $(OUT)/repro

perf: $(STAMP)
	$(BIN)/herdsim perf all

soak: $(STAMP)
	$(BIN)/python -m herdsim.scripts.soak

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .ruff_cache
