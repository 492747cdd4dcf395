"""Issue 13, the command line and its files: stale ``repro`` runs, runaway bench grids, killed bench runs
(no orphaned worker or resource tracker), header-only result folders, and every damaged file or bad option
reported in one line with exit status 2, the files left as they were."""

from __future__ import annotations

import csv
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

from herdsim.scripts import cli as cli_module
from herdsim.scripts.bench import store as bench_store
from herdsim.scripts.bench.episode import run_cell
from herdsim.scripts.bench.execution import run_grid
from herdsim.scripts.bench.grid import HOLD_AFTER_ENV, MAX_CELLS, ROW_FIELDS, Cell, EpisodeOptions, Grid, parse_seeds
from herdsim.scripts.bench.store import ResultStore
from herdsim.scripts.cli import main


def cli(argv: list[str], capsys) -> tuple[int, list[str]]:
    """Exit status of ``herdsim argv`` (in this process) and its non-empty stderr lines."""
    try:
        code = main(argv)
    except SystemExit as stop:
        code = stop.code
    return code, [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_until_gone(pids: list[int], limit: float = 60.0) -> list[int]:
    """The ``pids`` still running after at most ``limit`` s (a bound for a failure, not a timing claim)."""
    end = time.monotonic() + limit
    while any(running(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.05)
    return [p for p in pids if running(p)]


def wait_for_rows(proc: subprocess.Popen, results: Path, rows: int) -> None:
    """Wait (no deadline: the run holds there) until ``results`` has ``rows`` rows, failing if ``proc`` ends."""
    while not (results.exists() and results.read_text().count("\n") >= rows + 1):
        assert proc.poll() is None, f"the run ended (status {proc.returncode}) before storing {rows} rows"
        time.sleep(0.05)


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")


# --- item 1: repro stores the options of every run --------------------------------------------------------

REPRO = ["repro", "--cases", "case1", "--methods", "shepherding", "--no-track", "--no-figures"]


def repro_m2(folder: Path) -> float:
    return json.loads((folder / "metrics.json").read_text())["runs"][0]["m2"]


@pytest.fixture(scope="module")
def repro_done(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("repro") / "rp"
    assert main([*REPRO, "--seconds", "1", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(("flags", "made", "wanted"), [
    (["--seconds", "1", "--seed", "3"], "seed=0", "seed=3"),
    (["--seconds", "2"], "seconds=1", "seconds=2"),
    (["--seconds", "1", "--dt", "0.02"], "dt=0.01", "dt=0.02"),
])
def test_repro_refuses_runs_made_with_other_options(repro_done, tmp_path, capsys, flags, made, wanted):
    out = tmp_path / "rp"
    shutil.copytree(repro_done, out)
    before = snapshot(out)
    code, err = cli([*REPRO, *flags, "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1, err
    assert "case1__shepherding.npz" in err[0] and made in err[0] and wanted in err[0] and "--force" in err[0]
    assert snapshot(out) == before  # metrics.json keeps seed 0's numbers under seed 0's label


def test_repro_reuses_only_the_same_options_and_force_reruns(repro_done, tmp_path, capsys):
    out = tmp_path / "rp"
    shutil.copytree(repro_done, out)
    run = (out / "runs" / "case1__shepherding.npz").read_bytes()
    capsys.readouterr()
    assert main([*REPRO, "--seconds", "1", "--out", str(out)]) == 0  # the same options: reused
    assert (out / "runs" / "case1__shepherding.npz").read_bytes() == run
    assert "already done" in capsys.readouterr().err  # and said so (herdsim's INFO messages reach stderr)
    assert repro_m2(out) == repro_m2(repro_done)
    assert main([*REPRO, "--seconds", "1", "--seed", "3", "--force", "--out", str(out)]) == 0
    fresh = tmp_path / "fresh"
    assert main([*REPRO, "--seconds", "1", "--seed", "3", "--out", str(fresh)]) == 0
    assert repro_m2(out) == repro_m2(fresh)  # the seed-3 numbers, not the seed-0 ones
    assert abs(repro_m2(out) - repro_m2(repro_done)) > 1e-3
    assert json.loads((out / "metrics.json").read_text())["seed"] == 3


def test_repro_refuses_a_run_without_recorded_options(repro_done, tmp_path, capsys):
    from herdsim.envs.study import Trajectory

    out = tmp_path / "rp"
    shutil.copytree(repro_done, out)
    path = out / "runs" / "case1__shepherding.npz"
    traj = Trajectory.load(path)
    del traj.info["options"]  # as an older herdsim wrote it
    traj.save(path)
    before = snapshot(out)
    code, err = cli([*REPRO, "--seconds", "1", "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and "unrecorded options" in err[0] and "--force" in err[0], err
    assert snapshot(out) == before


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage", "pickle"])
def test_repro_reports_a_damaged_run_file(repro_done, tmp_path, capsys, damage):
    out = tmp_path / "rp"
    shutil.copytree(repro_done, out)
    path = out / "runs" / "case1__shepherding.npz"
    data = path.read_bytes()
    path.write_bytes({"truncated": data[: len(data) // 2], "empty": b"", "garbage": bytes(range(256)) * 8,
                      "pickle": pickle.dumps({"not": "a run"})}[damage])
    before = snapshot(out)
    code, err = cli([*REPRO, "--seconds", "1", "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1, err
    assert "case1__shepherding.npz" in err[0] and "delete it" in err[0] and "--force" in err[0]
    assert "pickle" not in err[0]  # numpy's advice to load it unsafely never reaches the user
    assert snapshot(out) == before


@pytest.mark.parametrize(("flags", "expect"), [
    (["--seed", "-1"], "--seed -1"), (["--dt", "0"], "--dt 0"), (["--seconds", "-2"], "--seconds -2"),
])
def test_repro_bad_flags_in_one_line(tmp_path, capsys, flags, expect):
    code, err = cli([*REPRO, *flags, "--out", str(tmp_path / "rp")], capsys)
    assert code == 2 and len(err) == 1 and expect in err[0], err
    assert not (tmp_path / "rp").exists()


# --- item 2: a huge grid is refused before anything is expanded -----------------------------------------


def test_huge_seed_range_is_refused_before_any_work(tmp_path, capsys):
    tracemalloc.start()
    try:
        code, err = cli(["bench", "--sizes", "4", "--seeds", "0-99999999", "--out", str(tmp_path / "b")], capsys)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2 and len(err) == 1 and str(MAX_CELLS) in err[0] and "--seeds" in err[0], err
    assert peak < 20e6  # nothing was expanded (100 million seeds would take gigabytes)
    assert not (tmp_path / "b").exists()
    with pytest.raises(ValueError, match="MAX_CELLS"):
        Grid(policies=("idle",), seeds=range(10**9))
    with pytest.raises(ValueError, match="MAX_CELLS"):
        parse_seeds(["0-99999999"])
    with pytest.raises(ValueError, match="MAX_CELLS"):  # no single axis is too long, the product is
        Grid(policies=("idle",), sizes=tuple(range(2, 402)), seeds=tuple(range(400)))


# --- item 3: a killed bench run leaves no process behind ------------------------------------------------

BENCH = ["--policies", "shepherding", "idle", "--sizes", "6", "--seeds", "0-3", "--seconds", "4", "--workers", "2",
         "--no-plots", "--no-progress"]


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default, so Python installs its Ctrl-C handler even when
    the test session itself runs as a shell's background job (which starts with SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_bench(out: Path, hold_after: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "herdsim.scripts.cli", "bench", *BENCH, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, HOLD_AFTER_ENV: str(hold_after)}, preexec_fn=_default_sigint)


def bench_grid() -> Grid:
    return Grid(policies=("shepherding", "idle"), sizes=(6,), seeds=(0, 1, 2, 3),
                options=EpisodeOptions(episode_seconds=4.0))


@needs_proc
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_stops_the_workers_keeps_the_rows_and_says_so(tmp_path, signum):
    out = tmp_path / "bench"
    proc = start_bench(out, hold_after=2)
    wait_for_rows(proc, out / "results.csv", 2)
    kids = children(proc.pid)
    assert len(kids) >= 2  # the pool's workers (and the resource tracker)
    proc.send_signal(signum)
    _, stderr = proc.communicate()
    assert proc.returncode == 128 + signum
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert lines == ["herdsim bench: interrupted, 2 cells kept, rerun to resume"], stderr
    assert wait_until_gone(kids) == []
    with open(out / "results.csv", newline="") as fh:
        kept = [row["key"] for row in csv.DictReader(fh)]
    assert len(kept) == 2
    assert len(json.loads((out / "results.json").read_text())["rows"]) == 2  # written on the way out
    report = run_grid(bench_grid(), out, workers=1, progress=False)
    assert sorted(report.skipped) == sorted(kept) and len(report.ran) == 6


@needs_proc
def test_sigkill_of_the_parent_leaves_no_worker_or_tracker(tmp_path):
    out = tmp_path / "bench"
    proc = start_bench(out, hold_after=1)
    wait_for_rows(proc, out / "results.csv", 1)
    kids = children(proc.pid)
    assert len(kids) >= 2
    proc.kill()
    proc.communicate()
    assert wait_until_gone(kids) == []  # the workers saw their parent go, and then the tracker had no client
    with open(out / "results.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 1
    report = run_grid(bench_grid(), out, workers=1, progress=False)
    assert len(report.skipped) == 1 and len(report.ran) == 7


@needs_proc
def test_a_worker_without_the_kernel_signal_still_exits_with_its_parent():
    """The portable half of the parent watch (a thread polling the parent's pid), on its own."""
    child = ("import os, time; from herdsim.scripts.bench.execution import _die_with_parent; "
             "_die_with_parent(os.getppid(), 0.05, pdeathsig=False); print(os.getpid(), flush=True); time.sleep(600)")
    parent = ("import subprocess, sys, time; "
              f"c = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=subprocess.PIPE, text=True); "
              "print(c.stdout.readline().strip(), flush=True); time.sleep(600)")
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    try:
        grandchild = int(proc.stdout.readline())
        assert running(grandchild)
    finally:
        proc.kill()
        proc.communicate()
    assert wait_until_gone([grandchild]) == []


# --- item 4: a run that fails validation writes nothing; a folder without rows is empty -------------------


def test_failed_validation_writes_nothing(tmp_path, capsys):
    out = tmp_path / "b"
    code, err = cli(["bench", "--policies", "idle", "--sizes", "4", "--seeds", "0", "--workers", "0",
                     "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and "workers = 0" in err[0], err
    assert not out.exists()
    with pytest.raises(ValueError, match="workers"):
        run_grid(Grid(policies=("idle",), sizes=(4,), seeds=(0,)), out, workers=0, progress=False)
    assert not (out / "results.csv").exists()


def test_a_missing_ray_is_reported_before_any_file(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # ``import ray`` raises ImportError, as without Ray installed
    out = tmp_path / "b"
    code, err = cli(["bench", "--policies", "idle", "--sizes", "4", "--seeds", "0", "--ray", "--out", str(out)],
                    capsys)
    assert code == 2 and len(err) == 1 and "pip install" in err[0], err
    assert not (out / "results.csv").exists()


def test_a_folder_without_result_rows_counts_as_empty(tmp_path, capsys):
    out = tmp_path / "b"
    out.mkdir()
    (out / "results.csv").write_text(",".join(ROW_FIELDS) + "\n")  # header only, as a failed run left it
    (out / "results.json").write_text(json.dumps({"options": {"episode_seconds": 0.5}}))
    code, err = cli(["bench", "--policies", "idle", "--sizes", "4", "--seeds", "0", "--seconds", "0.2",
                     "--workers", "1", "--no-plots", "--no-progress", "--out", str(out)], capsys)
    assert code == 0, err
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and float(rows[0]["sim_seconds"]) == pytest.approx(0.2)
    assert json.loads((out / "results.json").read_text())["options"]["episode_seconds"] == 0.2


# --- items 8-9: damaged result files, one line each, nothing changed ------------------------------------

SMALL = ["bench", "--policies", "idle", "--sizes", "4", "--seeds", "0-2", "--seconds", "0.2", "--workers", "1",
         "--no-plots", "--no-progress"]


@pytest.fixture(scope="module")
def bench_done(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "b"
    assert main([*SMALL, "--out", str(out)]) == 0
    return out


def _edit_line(path: Path, index: int, edit) -> None:
    lines = path.read_bytes().split(b"\n")
    lines[index] = edit(lines[index])
    path.write_bytes(b"\n".join(lines))


DAMAGES = {
    "row cut to 10 fields": (lambda d: _edit_line(d / "results.csv", 2, lambda l: b",".join(l.split(b",")[:10])),
                             f"results.csv' line 3 has 10 fields, not {len(ROW_FIELDS)}"),
    "NUL line": (lambda d: (d / "results.csv").open("ab").write(b"\0\n"), "results.csv' line 5"),
    "garbage value": (lambda d: _edit_line(d / "results.csv", 2, lambda l: l.replace(b",0,", b",zz,", 1)),
                      "results.csv' line 3: column 'collisions' holds 'zz', not an integer"),
    "binary line": (lambda d: (d / "results.csv").open("ab").write(b"\xff\xfe\n"), "results.csv' line 5 is not text"),
    "truncated results.json": (lambda d: (d / "results.json").write_bytes((d / "results.json").read_bytes()[:60]),
                               "results.json' is damaged"),
    "deleted results.json": (lambda d: (d / "results.json").unlink(),
                             "results.json' is missing, but it records the episode options of the 3 results"),
    "other columns": (lambda d: (d / "results.csv").write_text("key,policy,colour\nx,y,z\n"), "has columns"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_damaged_results_are_reported_in_one_line_and_left_alone(bench_done, tmp_path, capsys, damage):
    out = tmp_path / "b"
    shutil.copytree(bench_done, out)
    make, expect = DAMAGES[damage]
    make(out)
    before = snapshot(out)
    code, err = cli([*SMALL, "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1, err
    assert expect in err[0] and "--force" in err[0], err
    assert snapshot(out) == before
    assert main([*SMALL, "--force", "--out", str(out)]) == 0  # the way out the message names
    with open(out / "results.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 3


def test_a_row_cut_by_a_kill_is_rerun_not_reported(bench_done, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(bench_done, out)
    with open(out / "results.csv", "a") as fh:
        fh.write("idle|aggregate|default|n=4|seed=9|pointmass,idle,aggr")  # no newline: the kill's cut
    report = run_grid(Grid(policies=("idle",), sizes=(4,), seeds=(0, 1, 2),
                           options=EpisodeOptions(episode_seconds=0.2)), out, workers=1, progress=False)
    assert report.ran == [] and len(report.rows) == 3
    assert (out / "results.csv").read_bytes() == (bench_done / "results.csv").read_bytes()


# --- item 8-9: bad options and configuration files --------------------------------------------------------


@pytest.mark.parametrize(("text", "expect"), [
    (b"seeds = [{a=1}]\n", "seeds holds {'a': 1}"),
    (b'policies = ["idle"]\nsizes = [4]\nseeds = [0]\nepisode_seconds = 0.2\nvideo = 3\n', "video = 3"),
    (b"seeds = [\n", "is not valid TOML"),
    (b"\x00\xff\xfe\x89PNG", "is not a text (UTF-8) TOML file"),
    (b"bench = 3\n", "bench = 3"),
    (b"sizes = [4.5]\n", "Grid.sizes holds 4.5"),
    (b'policies = [3]\n', "Grid.policies holds 3"),
    (b"workers = true\n", "workers = True"),
    (b'losses = ["a"]\n', "Grid.losses"),
])
def test_bench_config_errors_name_the_file_and_field(tmp_path, capsys, text, expect):
    path = tmp_path / "bench.toml"
    path.write_bytes(text)
    out = tmp_path / "b"
    code, err = cli(["bench", "--config", str(path), "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1, err
    assert str(path) in err[0] and expect in err[0], err
    assert not out.exists()  # checked before any file is made or any cell runs


@pytest.mark.parametrize(("text", "expect"), [
    (b"seed = 1.5\n", "MissionConfig.seed = 1.5"),
    (b"n_drones = 4.5\n", "MissionConfig.n_drones = 4.5"),
    (b"seconds = [\n", "is not valid TOML"),
    (b"\x00\xff\xfe\x89PNG", "is not a text (UTF-8) TOML file"),
])
def test_fly_config_errors_name_the_file_and_field(tmp_path, capsys, text, expect):
    path = tmp_path / "fly.toml"
    path.write_bytes(text)
    out = tmp_path / "f"
    code, err = cli(["fly", "--config", str(path), "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1, err
    assert str(path) in err[0] and expect in err[0], err
    assert not out.exists()


@pytest.mark.parametrize(("flags", "expect"), [
    (["--control-hz", "0"], "--control-hz 0"),
    (["--control-hz", "nan"], "--control-hz nan"),
    (["--control-hz", "7"], "FlightConfig.control_dt"),
    (["--seed", "-1"], "MissionConfig.seed = -1"),
    (["--fps", "0"], "--fps 0"),
])
def test_fly_bad_flags_in_one_line(tmp_path, capsys, flags, expect):
    out = tmp_path / "f"
    code, err = cli(["fly", "--drones", "4", *flags, "--out", str(out)], capsys)
    assert code == 2 and len(err) == 1 and expect in err[0], err
    assert not out.exists()


# --- issue 10: the CLI hides no bug, the store rewrites no JSON per row ----------------------------------


def test_a_bug_in_a_run_keeps_its_traceback(tmp_path, monkeypatch):
    from herdsim.scripts.bench import cli as bench_cli

    def broken(*args, **kwargs):
        raise ValueError("a bug, not a user error")

    monkeypatch.setattr(bench_cli, "run_grid", broken)
    with pytest.raises(ValueError, match="a bug"):
        main(["bench", "--policies", "idle", "--sizes", "4", "--seeds", "0", "--out", str(tmp_path / "b")])


def test_a_missing_sub_command_module_is_an_error_not_a_hidden_command(monkeypatch):
    monkeypatch.setitem(cli_module.COMMANDS, "ghost", ("herdsim.scripts.no_such_module", "gone"))
    with pytest.raises(ModuleNotFoundError, match="no_such_module"):
        cli_module.build_parser()


def test_result_store_writes_the_json_at_open_and_close_only(tmp_path, monkeypatch):
    grid = Grid(policies=("idle",), sizes=(4,), seeds=tuple(range(40)), options=EpisodeOptions(episode_seconds=0.1))
    row = run_cell(Cell("idle", "aggregate", None, 4, 0, "pointmass"), grid.options)
    writes = []
    real = bench_store.write_json
    monkeypatch.setattr(bench_store, "write_json", lambda path, obj: (writes.append(path), real(path, obj)))
    with ResultStore(tmp_path, grid) as store:
        opened = (tmp_path / "results.json").read_bytes()
        for seed in range(40):
            store.append({**row, "seed": seed, "key": Cell("idle", "aggregate", None, 4, seed, "pointmass").key})
        assert (tmp_path / "results.json").read_bytes() == opened  # 40 rows, no rewrite
    assert len(writes) == 2
    assert len(json.loads((tmp_path / "results.json").read_text())["rows"]) == 40
    with open(tmp_path / "results.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 40
    store.close()  # idempotent
    assert len(writes) == 2


def test_fly_video_errors_in_one_line_and_no_half_made_file(tmp_path, capsys):
    code, err = cli(["fly", "--drones", "4", "--seconds", "0.1", "--video", str(tmp_path / "v.avi"),
                     "--out", str(tmp_path / "f")], capsys)
    assert code == 2 and len(err) == 1 and "--video" in err[0] and "suffix" in err[0], err
    videos = tmp_path / "videos"
    videos.mkdir()
    env = {**os.environ, "MUJOCO_GL": "glfw", "DISPLAY": ""}  # no working renderer
    out = subprocess.run([sys.executable, "-m", "herdsim.scripts.cli", "fly", "--drones", "2", "--flight",
                          "aggregate", "--seconds", "0.1", "--out", str(tmp_path / "g"), "--video",
                          str(videos / "v.mp4")], capture_output=True, text=True, env=env)
    assert out.returncode == 2 and "MUJOCO_GL=" in out.stderr
    assert list(videos.iterdir()) == []  # the video's temporary file went with the failure


@pytest.mark.parametrize(("flags", "expect"), [(["--window", "0"], "soak.window = 0.0"),
                                               (["--seed", "-1"], "MissionConfig.seed = -1")])
def test_soak_options_in_one_line(capsys, flags, expect):
    from herdsim.scripts.soak import main as soak_main

    assert soak_main(flags) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and expect in err[0], err
