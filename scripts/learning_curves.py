"""The normalised score against training: the checkpoints a trainer saved, run through the harness.

Every trainer of ``herdsim train`` saves its actor every ``--checkpoint-every`` agent-steps (``bc``: every
round) as ``OUT/checkpoints/step_<agent-steps>.pt`` (weights-only, with ``agent_steps`` and ``wall_s`` in
the metadata) and at the end scores them here:

    rows = score_checkpoints("results/train_ippo")   # -> OUT/score_curve.csv and OUT/score_curve.png
    draw_score_curves({"seed 0": "results/train_ippo_s0", "seed 1": "results/train_ippo_s1"},
                      "docs/img/ippo_score.png", "IPPO on aggregate, n = 20")

    python -m herdsim.scripts.learning_curves results/train_ippo_s0 results/train_ippo_s1 --plot fig.png

Each checkpoint plays the task on point masses at the training size on held-out seeds (1000 on, the same
as the final evaluation's first seeds), through :func:`~herdsim.scripts.bench.execution.run_grid`, so the
score is the harness's (:mod:`herdsim.envs.benchmark.score`: 0 is ``idle``, 1 the shepherding scheme on the
same seeds). The harness's rows stay in ``OUT/score_curve/`` (a rerun only plays new checkpoints).
"""

from __future__ import annotations

import argparse
import csv
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

CHECKPOINT_EVERY_HELP = "agent-steps between the actors saved in OUT/checkpoints/ (scored at the end)"
CURVE_SEEDS_HELP = "evaluation seeds of each saved actor for OUT/score_curve.png (0: no curve)"
"""Help of the trainers' ``--checkpoint-every`` and ``--curve-seeds`` (one option for every algorithm)."""


def curve_seeds(count: int) -> tuple[int, ...]:
    """The evaluation seeds of each checkpoint: ``count`` from 1000 on (held out from training, whose worlds
    are seeded from 0; the same as the final evaluation's first seeds)."""
    return tuple(range(1000, 1000 + int(count)))


CURVE_FIELDS = ("agent_steps", "wall_s", "score", "score_ci", "seeds", "m2", "lost", "checkpoint")
"""Columns of ``score_curve.csv``: the checkpoint's agent-steps and wall time of training (s), its mean
score over the seeds with the 95 % half-interval, the mean final M2 (m) and drones lost, its path."""

STEP_FILE = re.compile(r"step_(\d+)\.pt$")


def checkpoint_path(out: str | Path, agent_steps: int) -> Path:
    """Where a trainer saves its actor after ``agent_steps``: ``OUT/checkpoints/step_<agent_steps>.pt``."""
    return Path(out) / "checkpoints" / f"step_{int(agent_steps)}.pt"


def clear_curve(out: str | Path) -> int:
    """Remove what an earlier run left in ``out`` for its score curve (``checkpoints/step_*.pt``,
    ``score_curve.csv``, ``score_curve.png``, ``score_curve/``): a trainer calls it before it starts, so a
    new run's curve never mixes in an old run's actors or reuses their stored episodes. Returns the
    checkpoints removed."""
    import shutil

    out = Path(out)
    old = [path for path in (out / "checkpoints").glob("step_*.pt") if STEP_FILE.search(path.name)]
    for path in old:
        path.unlink()
    for name in ("score_curve.csv", "score_curve.png"):
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / "score_curve", ignore_errors=True)
    return len(old)


def saved_checkpoints(out: str | Path) -> list[tuple[int, float, Path]]:
    """``(agent_steps, wall_s, path)`` of every ``OUT/checkpoints/step_*.pt``, in order of agent-steps."""
    from herdsim.controllers.learned import load_actor

    found = []
    for path in (Path(out) / "checkpoints").glob("step_*.pt"):
        if STEP_FILE.search(path.name):
            info = load_actor(path)[1]
            found.append((int(info["agent_steps"]), float(info.get("wall_s", math.nan)), path))
    return sorted(found)


def score_checkpoints(out: str | Path, task: str = "aggregate", n: int | None = None,
                      seeds: Sequence[int] = curve_seeds(3), episode_seconds: float | None = None,
                      workers: int = 1, plot: bool = True, title: str | None = None) -> list[dict[str, Any]]:
    """Score every saved checkpoint of the run in ``out`` through the harness.

    Args:
        out: the trainer's output folder (``checkpoints/step_*.pt`` in it).
        task: the task played (a scored task: ``aggregate`` or ``track``).
        n: swarm size (default: the checkpoint's ``n_drones`` or its ``args``' first size).
        seeds: evaluation seeds (held out from training).
        episode_seconds: episode length, s (default: the task's).
        workers: harness processes.
        plot: also draw ``OUT/score_curve.png``.
        title: the figure's title.

    Returns:
        One row per checkpoint (:data:`CURVE_FIELDS`), also written to ``OUT/score_curve.csv``.
    """
    from herdsim.controllers.learned import load_actor
    from herdsim.envs.io import UserInputError, atomic_path
    from herdsim.scripts.bench.execution import run_grid
    from herdsim.scripts.bench.grid import EpisodeOptions, Grid
    from herdsim.scripts.bench.leaderboard import mean_interval

    out = Path(out)
    saved = saved_checkpoints(out)
    if not saved:
        raise UserInputError(f"no checkpoints in {str(out / 'checkpoints')!r}: train with --checkpoint-every "
                             "(every herdsim train algorithm saves them there)")
    if n is None:
        n = training_size(load_actor(saved[0][2])[1])
    names = {path: f"learned:{path}" for _, _, path in saved}
    grid = Grid(policies=tuple(names.values()), tasks=(task,), sizes=(n,), seeds=tuple(seeds),
                options=EpisodeOptions(episode_seconds=episode_seconds))
    rows = run_grid(grid, out / "score_curve", workers=workers, progress=False).rows
    curve = []
    for steps, wall, path in saved:
        mine = [r for r in rows if r["policy"] == names[path]]
        score, half, count = mean_interval(r["score"] for r in mine)
        curve.append({"agent_steps": steps, "wall_s": wall, "score": score, "score_ci": half, "seeds": count,
                      "m2": _mean(r["m2"] for r in mine), "lost": _mean(r["lost"] for r in mine),
                      "checkpoint": str(path)})
    with atomic_path(out / "score_curve.csv") as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CURVE_FIELDS)
        writer.writeheader()
        writer.writerows(curve)
    if plot:
        draw_score_curves({out.name: curve}, out / "score_curve.png", title or f"{out.name}: {task}, n = {n}")
    return curve


def curve_summary(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The score curve as a checkpoint's JSON keeps it: agent-steps, wall time, score and its interval."""
    return [{k: row[k] for k in ("agent_steps", "wall_s", "score", "score_ci") if k in row} for row in rows]


def training_size(info: Mapping[str, Any]) -> int:
    """The swarm size a checkpoint trained at (its ``n_drones``, else the last size of its ``args``)."""
    if "n_drones" in info:
        return int(info["n_drones"])
    args = info.get("args", {})
    return int(args["n_drones"] if args.get("n_drones") else args["sizes"][-1])


def _mean(values: Any) -> float:
    values = [float(v) for v in values]
    return sum(values) / len(values) if values else math.nan


def read_curve(run: str | Path) -> list[dict[str, float]]:
    """The rows of ``RUN/score_curve.csv`` (numbers as floats)."""
    with open(Path(run) / "score_curve.csv", newline="") as fh:
        return [{k: float(v) for k, v in row.items() if k != "checkpoint"} for row in csv.DictReader(fh)]


def draw_score_curves(runs: Mapping[str, str | Path | Sequence[Mapping[str, float]]], path: str | Path,
                      title: str) -> str:
    """Score against agent-steps (left) and against training wall time (right), one line per run
    (``runs``: label → its folder, or its rows), with the 95 % intervals shaded and idle (0) and shepherding
    (1) as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from herdsim.scripts.figures import save

    fig, axes = plt.subplots(1, 2, figsize=(7.0, 2.8), layout="constrained")
    for label, run in runs.items():
        rows = read_curve(run) if isinstance(run, str | Path) else run
        score = np.array([float(r["score"]) for r in rows])
        half = np.nan_to_num(np.array([float(r["score_ci"]) for r in rows]))
        for ax, key, scale in zip(axes, ("agent_steps", "wall_s"), (1.0, 1.0 / 60.0), strict=True):
            x = np.array([float(r[key]) for r in rows]) * scale
            (line,) = ax.plot(x, score, "o-", ms=3, lw=1.0, label=label)
            ax.fill_between(x, score - half, score + half, color=line.get_color(), alpha=0.15, lw=0)
    for ax, xlabel in zip(axes, ("agent-steps", "training wall time [min]"), strict=True):
        ax.axhline(1.0, ls="--", color="0.3", lw=1)
        ax.axhline(0.0, ls=":", color="0.3", lw=1)
        ax.set_xlabel(xlabel, fontsize=7)
        ax.set_ylabel("normalised score (1 = shepherding, 0 = idle)", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[0].legend(fontsize=6)
    fig.suptitle(title, fontsize=8)
    return save(fig, Path(path))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m herdsim.scripts.learning_curves", description=__doc__.split(
        "\n\n")[0])
    parser.add_argument("runs", nargs="+", help="trainer output folders (checkpoints/step_*.pt in each)")
    parser.add_argument("--task", default="aggregate")
    parser.add_argument("--workers", type=int, default=1, help="harness processes")
    parser.add_argument("--plot", metavar="PNG", help="also draw every run's curve in one figure here")
    parser.add_argument("--title", default="normalised score during training")
    args = parser.parse_args(argv)
    for run in args.runs:
        rows = score_checkpoints(run, task=args.task, workers=args.workers)
        last = rows[-1]
        print(f"{run}: {len(rows)} checkpoints, last at {last['agent_steps']:.0f} agent-steps: score "
              f"{last['score']:.3f} ± {last['score_ci']:.3f}")
    if args.plot:
        print(draw_score_curves({Path(r).name: r for r in args.runs}, args.plot, args.title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
