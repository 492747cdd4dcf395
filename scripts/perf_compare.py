"""``herdsim perf compare``: this checkout against an older revision, in alternating short slices.

    herdsim perf compare --base 27f78a7
    herdsim perf compare --base HEAD~3 --cases vec:pointmass:64:20 mission --rounds 30

On a shared machine the speed of one process drifts by ±50 % within a minute, so two benchmark runs one
after the other compare the machine's moods, not the code. Here two worker processes, one importing the
``--base`` revision (a temporary ``git worktree``) and one this checkout, build every case once and then run
it in turns, ``--slice`` seconds each, ``--rounds`` times (who goes first alternates). Each round gives one
ratio new / base under nearly the same load; the table shows the median rate of each side, the median ratio
and its interquartile range. Both workers run with ``OMP_NUM_THREADS=1``.

Cases (``--cases``), each scripted (the shepherding law on the observations):

* ``vec:BACKEND:WORLDS:N``: the native vector env (``HerdVectorEnv``), agent-steps/s;
* ``parallel:BACKEND:N`` / ``gym:BACKEND:N``: one world behind PettingZoo's ``ParallelEnv`` or the Gymnasium
  env, agent-steps/s (episodes reset as they end);
* ``mission``: the 50-drone flight of ``herdsim fly`` from 12 s on (airborne, aggregating), real-time factor;
* ``fly``: the same with what ``FlightMission.run`` adds to every step: the collision check, and the metrics row
  at 10 Hz (real-time factor);
* ``scheme:LAYOUT:N``: the shepherding scheme of ``herdsim perf pointmass`` on its held ``start`` or ``settled``
  layout of N point masses (no env), control steps/s;
* ``metrics:N``: ``metrics.snapshot`` (every swarm metric, the void included: what a flight records at 10 Hz and
  an env's info carries) of a compact cloud of N robots, snapshots/s.

The worker file is run by path and imports only APIs older revisions have too, so either side may be any
revision since the batched core.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

DEFAULT_CASES = ("vec:pointmass:64:20", "vec:pointmass:16:20", "vec:mujoco:16:50", "parallel:pointmass:50",
                 "gym:pointmass:50", "parallel:mujoco:50", "mission")
READY = "ready"


# --- the worker: runs in its own process, importing whichever herdsim PYTHONPATH gives ----------------------

def _vector_case(backend: str, worlds: int, n: int) -> Callable[[float], float]:
    from herdsim.controllers.policies import ShepherdingPolicy
    from herdsim.envs.vector_env import HerdVectorEnv

    envs = HerdVectorEnv(num_envs=worlds, backend=backend, n_drones=n, task="aggregate")
    law, state = ShepherdingPolicy(), {"obs": envs.reset(seed=0)[0]}

    def run(seconds: float) -> float:
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            obs = state["obs"]
            state["obs"], _, _, _, info = envs.step(law(obs.reshape(worlds * n, -1)).reshape(worlds, n, -1))
            steps += int(info["acted"].sum())
        return steps / (time.perf_counter() - start)

    return run


def _single_case(api: str, backend: str, n: int) -> Callable[[float], float]:
    import numpy as np

    from herdsim.controllers.policies import ShepherdingPolicy
    from herdsim.envs.gym_env import HerdGymEnv
    from herdsim.envs.pettingzoo_env import HerdParallelEnv

    law = ShepherdingPolicy()
    if api == "parallel":
        env = HerdParallelEnv(backend=backend, n_drones=n, task="aggregate")

        def act(obs: dict) -> dict:
            return dict(zip(env.agents, law(np.stack([obs[a] for a in env.agents])), strict=True))

        def live(obs: dict) -> int:
            return len(env.agents)

        def ended(out: tuple) -> bool:
            return not env.agents
    else:
        env = HerdGymEnv(backend=backend, n_drones=n, task="aggregate")

        def act(obs: np.ndarray) -> np.ndarray:
            return law(obs)

        def live(obs: np.ndarray) -> int:
            return int(env.core.alive.sum())

        def ended(out: tuple) -> bool:
            return bool(out[2] or out[3])

    state = {"obs": env.reset(seed=0)[0]}

    def run(seconds: float) -> float:
        steps, start, obs = 0, time.perf_counter(), state["obs"]
        while time.perf_counter() - start < seconds:
            steps += live(obs)
            out = env.step(act(obs))
            obs = env.reset()[0] if ended(out) else out[0]
        state["obs"] = obs
        return steps / (time.perf_counter() - start)

    return run


def _mission_case(recorded: bool = False) -> Callable[[float], float]:
    from herdsim.envs.flight import FlightMission, MissionConfig

    mission = FlightMission(MissionConfig(n_drones=50, seconds=600.0))

    def take_off() -> None:
        mission.reset()
        for _ in range(600):  # 12 s: airborne and aggregating
            mission.step()

    take_off()
    dt = mission.core.dt
    stride = max(1, round(mission.config.record_every / dt))

    def run(seconds: float) -> float:
        steps, flying = 0, 0.0
        while flying < seconds:
            if mission.core.steps >= mission.core.max_steps:  # the 600 s are flown: again, off the clock
                take_off()
            start = time.perf_counter()
            for _ in range(50):
                mission.step()
                if recorded:
                    mission.collisions()
                    if (steps + 1) % stride == 0:
                        mission.record()
                steps += 1
                if mission.core.steps >= mission.core.max_steps:
                    break
            flying += time.perf_counter() - start
        return steps * dt / flying

    return run


def _metrics_case(n: int) -> Callable[[float], float]:
    import numpy as np

    from herdsim.envs.benchmark import metrics
    from herdsim.envs.benchmark.scenarios import attachment_cloud

    rng = np.random.default_rng(0)
    p = attachment_cloud(n, 2.5, rng)
    v, herding = rng.normal(size=p.shape), rng.random(n) < 0.3

    def run(seconds: float) -> float:
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            metrics.snapshot(p, v, 8.4, herding=herding, p_hat=p, v_hat=v, p_ref=np.zeros(2), v_ref=np.zeros(2))
            count += 1
        return count / (time.perf_counter() - start)

    return run


def _scheme_case(layout: str, n: int) -> Callable[[float], float]:
    from herdsim.scripts.perf_pointmass import measure

    def run(seconds: float) -> float:
        return measure(n, seconds, layout)["steps_per_s"]

    return run


def parse_case(spec: str) -> tuple:
    """``--cases`` entry → ``(kind, *arguments)``; ``ValueError`` saying the accepted forms if malformed."""
    kind, *rest = spec.split(":")
    forms = ("use vec:BACKEND:WORLDS:N, parallel:BACKEND:N, gym:BACKEND:N, mission, fly (BACKEND pointmass or mujoco), "
             "scheme:LAYOUT:N (LAYOUT start or settled) or metrics:N")
    shapes = {"vec": 3, "parallel": 2, "gym": 2, "mission": 0, "fly": 0, "scheme": 2, "metrics": 1}
    names = ("start", "settled") if kind == "scheme" else ("pointmass", "mujoco")
    named = kind in ("vec", "parallel", "gym", "scheme")  # the first field names a backend or a layout
    if shapes.get(kind) != len(rest) or (named and rest[0] not in names):
        raise ValueError(f"unknown case {spec!r}: {forms}")
    head, numbers = (rest[:1], rest[1:]) if named else ([], rest)
    try:
        sizes = [int(x) for x in numbers]
    except ValueError:
        raise ValueError(f"case {spec!r}: worlds and drones must be integers; {forms}") from None
    if any(x < 1 for x in sizes):
        raise ValueError(f"case {spec!r}: worlds and drones must be at least 1")
    return (kind, *head, *sizes)


def make_case(spec: str) -> Callable[[float], float]:
    """The timed callable of one ``--cases`` entry (see the module docstring)."""
    kind, *arguments = parse_case(spec)
    if kind == "vec":
        return _vector_case(*arguments)
    if kind in ("mission", "fly"):
        return _mission_case(recorded=kind == "fly")
    if kind == "scheme":
        return _scheme_case(*arguments)
    if kind == "metrics":
        return _metrics_case(*arguments)
    return _single_case(kind, *arguments)


def worker(cases: list[str]) -> None:
    """Build ``cases``, warm each up, say ``ready``; then answer every ``CASE SECONDS`` line with a rate."""
    built = {spec: make_case(spec) for spec in cases}
    for run in built.values():
        run(0.3)
    print(READY, flush=True)
    for line in sys.stdin:
        spec, seconds = line.split()
        print(built[spec](float(seconds)), flush=True)


# --- the driver -------------------------------------------------------------------------------------------

def checkout(revision: str, root: Path, into: Path) -> Path:
    """A detached ``git worktree`` of ``revision`` under ``into``, importable as ``herdsim`` from the returned
    folder (a ``herdsim`` link to the worktree); ``ValueError`` naming the revision if git cannot make it."""
    tree = into / "tree"
    done = subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", "-q", str(tree), revision],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise ValueError(f"cannot check out --base {revision!r}: {done.stderr.strip()}")
    (into / "herdsim").symlink_to(tree, target_is_directory=True)
    return into


def spawn(python_path: str | None, cases: list[str]) -> subprocess.Popen:
    """A worker process over ``cases`` importing herdsim from ``python_path`` (None: the installed one)."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    if python_path is not None:
        env["PYTHONPATH"] = python_path
    proc = subprocess.Popen([sys.executable, __file__, "--worker", *cases], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env)
    if proc.stdout.readline().strip() != READY:
        proc.kill()
        raise RuntimeError(f"a benchmark worker (PYTHONPATH={python_path}) failed to start; its error is above")
    return proc


def compare(base: subprocess.Popen, new: subprocess.Popen, case: str, rounds: int, seconds: float) -> dict:
    """Alternate ``case`` on the two workers ``rounds`` times; median rates, median ratio and its quartiles."""
    def ask(proc: subprocess.Popen) -> float:
        proc.stdin.write(f"{case} {seconds}\n")
        proc.stdin.flush()
        return float(proc.stdout.readline())

    rates: dict[str, list[float]] = {"base": [], "new": []}
    for k in range(rounds):
        order = (("base", base), ("new", new)) if k % 2 == 0 else (("new", new), ("base", base))
        for name, proc in order:
            rates[name].append(ask(proc))
    ratios = [n / b for n, b in zip(rates["new"], rates["base"], strict=True)]
    low, _, high = statistics.quantiles(ratios, n=4)
    return {"case": case, "base": statistics.median(rates["base"]), "new": statistics.median(rates["new"]),
            "ratio": statistics.median(ratios), "ratio_low": low, "ratio_high": high}


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        worker(argv[1:])
        return
    parser = argparse.ArgumentParser(prog="herdsim perf compare", description=__doc__.split("\n")[0])
    parser.add_argument("--base", required=True, help="git revision to compare this checkout against")
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES))
    parser.add_argument("--rounds", type=int, default=20, help="alternations per case (at least 4)")
    parser.add_argument("--slice", type=float, default=0.5, help="seconds of each turn")
    args = parser.parse_args(argv)
    if args.rounds < 4 or args.slice <= 0:
        parser.error("--rounds must be at least 4 and --slice positive")
    try:
        for case in args.cases:
            parse_case(case)
    except ValueError as err:
        parser.error(str(err))
    root = Path(__file__).resolve().parents[1]
    workers: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="herdsim-compare-") as scratch:
        try:
            base_path = checkout(args.base, root, Path(scratch))
        except ValueError as err:
            parser.error(str(err))
        try:
            workers.append(spawn(str(base_path), args.cases))
            workers.append(spawn(None, args.cases))
            base, new = workers
            print(f"base {args.base} against this checkout: {args.rounds} alternating {args.slice} s turns per case, "
                  "one core each (agent-steps/s; mission: real-time factor)\n")
            print("| case | base | this checkout | this / base (median) | interquartile range |")
            print("|---|---:|---:|---:|---:|")
            for case in args.cases:
                row = compare(base, new, case, args.rounds, args.slice)
                print(f"| {case} | {row['base']:,.1f} | {row['new']:,.1f} | {row['ratio']:.2f} | "
                      f"{row['ratio_low']:.2f}–{row['ratio_high']:.2f} |", flush=True)
            for proc in workers:
                proc.stdin.close()
                proc.wait(timeout=30)
        finally:
            for proc in workers:  # interrupted or failed: no worker outlives the driver
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(Path(scratch) / "tree")],
                           capture_output=True)


if __name__ == "__main__":
    main()
