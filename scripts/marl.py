"""``herdsim train --algorithm mappo|ippo|masac``: BenchMARL's multi-agent algorithms on herdsim's tasks.

    herdsim train --algorithm mappo --n-drones 20 --total-steps 40000000 --max-minutes 19 \
        --out results/train_mappo_n20 --checkpoint results/train_mappo_n20/mappo_aggregate.pt
    herdsim train --algorithm masac --n-drones 4 --worlds 4 --episode-seconds 4 --total-steps 4000 \
        --eval-seeds 1 --eval-sizes 4

herdsim's tasks enter BenchMARL through its documented extension path ("Creating a new task"):
:mod:`herdsim.scripts.marl_task` holds the task (a ``TaskClass`` over herdsim's native TorchRL env, group
``"drones"``, a root ``"state"`` for the centralised critics) and the experiment set-up. Every setting
is a YAML file in ``herdsim/scripts/conf/marl/`` (package data): the task (``aggregate.yaml``,
``track.yaml``), and herdsim's overrides of BenchMARL's own defaults (``experiment.yaml``, ``model.yaml``,
``mappo.yaml``, ``ippo.yaml``, ``masac.yaml``); the flags of :class:`Args` that are given override those.

The policies share their parameters over drones, behind a fixed observation normaliser; MAPPO and IPPO
are IndependentNormal, MASAC TanhNormal (squashed into the action box). The deterministic actor
(normaliser, Tanh MLP, the mean half of the last layer, for MASAC the squashing) is exactly a
:class:`~herdsim.controllers.learned.MLPActor`. It is exported as a weights-only checkpoint
that the harness (``learned:<path>``) runs, and evaluated there against ``shepherding`` and ``idle``.
Drones that have left stay in BenchMARL's batch as zero observations with zero reward and ``done``
set (BenchMARL has no per-agent mask); the world's episode ends at its time limit or with its last drone.

This module imports BenchMARL only when it trains (``herdsim train --help`` works without it).

Files in ``--out``: BenchMARL's experiment folder (its csv logs), ``progress.csv`` (one row per
iteration: agent-steps, wall time, reward per drone-step, finished episodes' mean return, losses),
``learning_curve.png``, the actor at ``--checkpoint`` with its ``.json`` metadata, and ``eval/``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from herdsim.scripts.learning_curves import CHECKPOINT_EVERY_HELP, CURVE_SEEDS_HELP

TASKS = ("aggregate", "track")
"""herdsim tasks BenchMARL trains on (the members of :class:`herdsim.scripts.marl_task.HerdTask`, lower case)."""

# ------------------------------------------------------------------------------------------------
# configuration: BenchMARL's defaults, herdsim's YAML overrides, then the command line


@dataclass(frozen=True)
class Args:
    """Settings of one BenchMARL run (every field is a ``--flag`` of ``herdsim train --algorithm <name>``;
    None: the value of the YAML files in ``conf/marl``). Subclassed per algorithm (:attr:`algorithm`)."""

    algorithm: ClassVar[str] = "mappo"
    task: str = field(default="aggregate", metadata={"help": "herdsim task (a HerdTask member, lower case)"})
    seed: int = field(default=0, metadata={"help": "seed of BenchMARL's experiment and the training worlds"})
    n_drones: int | None = field(default=None, metadata={"help": "swarm size of training"})
    worlds: int | None = field(default=None, metadata={
        "help": "worlds of the batched env per collection (on-policy batch: 200 steps of each; off-policy: 50)"})
    episode_seconds: float | None = field(default=None, metadata={"help": "training episode length, s"})
    total_steps: int | None = field(default=None, metadata={"help": "agent-steps (drone × control step)"})
    hidden: tuple[int, ...] | None = field(default=None, metadata={"help": "hidden widths of actor and critic"})
    learning_rate: float | None = field(default=None, metadata={"help": "Adam step size"})
    gamma: float | None = field(default=None, metadata={"help": "discount per control step"})
    max_minutes: float | None = field(default=None, metadata={"help": "stop training after this wall time"})
    threads: int = field(default=1, metadata={"help": "torch threads"})
    eval_seeds: int = field(default=20, metadata={"help": "harness evaluation seeds at the end (0: none)"})
    eval_sizes: tuple[int, ...] = field(default=(20,), metadata={"help": "swarm sizes of the evaluation"})
    eval_seconds: float | None = field(default=None, metadata={
        "help": "episode length of the evaluation, s (default: the task's)"})
    out: str | None = field(default=None, metadata={"help": "output folder (default: results/train_<algorithm>)"})
    checkpoint: str | None = field(default=None, metadata={"help": "final actor (default: OUT/policy.pt)"})
    checkpoint_every: int = field(default=2_000_000, metadata={"help": CHECKPOINT_EVERY_HELP})
    curve_seeds: int = field(default=3, metadata={"help": CURVE_SEEDS_HELP})

    def __post_init__(self) -> None:
        from herdsim.controllers.base import check_choice, check_range

        check_choice("Args", "task", self.task, TASKS)
        for name in ("n_drones", "worlds", "total_steps", "threads", "checkpoint_every"):
            if getattr(self, name) is not None:
                check_range("Args", name, getattr(self, name), 1)
        check_range("Args", "eval_seeds", self.eval_seeds, 0)
        check_range("Args", "curve_seeds", self.curve_seeds, 0)
        if self.hidden is not None and (not self.hidden or any(h < 1 for h in self.hidden)):
            raise ValueError(f"Args.hidden = {self.hidden} is invalid: give one or more widths >= 1")

    def overrides(self) -> dict[str, dict[str, Any]]:
        """The flags given, as keys of the task's ``env``, the ``experiment`` and the ``model`` configurations."""
        env = {k: v for k, v in (("n_drones", self.n_drones), ("episode_seconds", self.episode_seconds))
               if v is not None}
        experiment: dict[str, Any] = {k: v for k, v in (("lr", self.learning_rate), ("gamma", self.gamma))
                                      if v is not None}
        if self.worlds is not None:
            experiment.update(on_policy_n_envs_per_worker=self.worlds, off_policy_n_envs_per_worker=self.worlds,
                              on_policy_collected_frames_per_batch=self.worlds * ON_POLICY_STEPS,
                              off_policy_collected_frames_per_batch=self.worlds * OFF_POLICY_STEPS,
                              on_policy_minibatch_size=min(800, self.worlds * ON_POLICY_STEPS))
        model = {"num_cells": list(self.hidden)} if self.hidden is not None else {}
        return {"env": env, "experiment": experiment, "model": model}


class MappoArgs(Args):
    algorithm: ClassVar[str] = "mappo"


class IppoArgs(Args):
    algorithm: ClassVar[str] = "ippo"


class MasacArgs(Args):
    algorithm: ClassVar[str] = "masac"


ON_POLICY_STEPS, OFF_POLICY_STEPS = 200, 50
"""Control steps of each world per collected batch under ``--worlds`` (on-policy, off-policy)."""


def output_folder(args: Args) -> Path:
    """``--out``, by default ``results/train_<algorithm>``."""
    return Path(args.out or f"results/train_{args.algorithm}")


def draw_learning_curve(rows: list[dict[str, Any]], path: Path, title: str) -> str | None:
    """``learning_curve.png``: reward per drone-step and finished episodes' return against agent-steps and
    wall time."""
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from herdsim.scripts.figures import save

    steps = np.array([r["agent_steps"] for r in rows], dtype=float)
    wall = np.array([r["wall_s"] for r in rows], dtype=float)
    fig, axes = plt.subplots(2, 2, figsize=(7, 5), layout="constrained")
    for row, (key, label) in enumerate((("reward_per_step", "reward per drone-step"),
                                        ("episode_return", "episode return per drone"))):
        y = np.array([r[key] for r in rows], dtype=float)
        for col, (x, xlabel) in enumerate(((steps, "agent-steps"), (wall / 60.0, "wall time [min]"))):
            keep = np.isfinite(y)
            axes[row, col].plot(x[keep], y[keep], ".-", ms=3, lw=1.0)
            axes[row, col].set_xlabel(xlabel, fontsize=8)
            axes[row, col].set_ylabel(label, fontsize=8)
            axes[row, col].tick_params(labelsize=7)
    fig.suptitle(title, fontsize=9)
    return save(fig, path)


# ------------------------------------------------------------------------------------------------
# training


@dataclass(frozen=True, eq=False)
class Trained:
    """What :func:`train` returns: the checkpoint's metadata, the BenchMARL experiment, the exported actor."""

    meta: dict[str, Any]
    experiment: Any
    actor: Any


def train(args: Args) -> Trained:
    """Train with BenchMARL, export the actor to ``--checkpoint``, evaluate it with the harness."""
    import benchmarl
    import torch
    import torchrl

    from herdsim.envs.io import ensure_writable_dir, write_json
    from herdsim.scripts.learning_curves import clear_curve, curve_seeds, curve_summary, score_checkpoints
    from herdsim.scripts.marl_task import Deadline, Progress, build_experiment, export_actor
    from herdsim.scripts.train import evaluate, hardware, save_actor

    torch.set_num_threads(args.threads)
    out = ensure_writable_dir(output_folder(args))
    clear_curve(out)  # an earlier run's actors must not enter this run's score curve
    checkpoint = Path(args.checkpoint) if args.checkpoint else out / "policy.pt"
    deadline = None if args.max_minutes is None else time.monotonic() + 60.0 * args.max_minutes
    progress = Progress(out / "progress.csv", deadline, checkpoint_every=args.checkpoint_every)
    experiment = build_experiment(args, out, [progress])
    env_config = experiment.task.config["env"]
    progress.n = n = int(env_config["n_drones"])
    progress.reward_scale = float(experiment.task.config["reward_scale"])
    progress.checkpoint_info = {"algorithm": args.algorithm, "task": args.task, "n_drones": n, "seed": args.seed}
    start = time.perf_counter()
    stopped_early = False
    try:
        experiment.run()
    except Deadline:  # BenchMARL prints "Experiment failed and is closing gracefully" on it
        stopped_early = True
        print(f"stopped at the {args.max_minutes:g}-minute limit")
    progress.finish()
    progress.save_checkpoint()  # the final actor ends the score curve
    wall = time.perf_counter() - start
    actor = export_actor(experiment)
    name = args.algorithm.upper()
    curve = draw_learning_curve(progress.rows, out / "learning_curve.png",
                                f"{name} (BenchMARL): {args.task}, n = {n}, {env_config['backend']}")
    meta: dict[str, Any] = _plain({
        "seed": args.seed, "task": args.task, "backend": env_config["backend"], "n_drones": n,
        "algorithm": f"{name}, BenchMARL {benchmarl.__version__} (torchrl {torchrl.__version__}), "
                     "parameters shared over drones",
        "args": dataclasses.asdict(args),
        "config": {"task": experiment.task.config, "experiment": experiment.config.__dict__,
                   "algorithm": experiment.algorithm_config.__dict__, "model": experiment.model_config.__dict__},
        "agent_steps": progress.rows[-1]["agent_steps"] if progress.rows else 0, "wall_s": wall,
        "stopped_at_time_limit": stopped_early, "hardware": hardware(), "parameters": actor.n_parameters(),
        "last_losses": json.loads(progress.rows[-1]["losses"]) if progress.rows else {},
        "checkpoint": str(checkpoint), "learning_curve": curve,
    })
    save_actor(actor, checkpoint, **meta)
    if args.curve_seeds and progress.rows:
        curve = score_checkpoints(out, args.task, n, curve_seeds(args.curve_seeds), args.eval_seconds,
                                  title=f"{name} (BenchMARL): {args.task}, n = {n}: score of the saved actors")
        meta["score_curve"] = curve_summary(curve)
    if args.eval_seeds:
        meta["evaluation"] = evaluate(checkpoint, args.task, args.eval_sizes, args.eval_seeds, out / "eval",
                                      args.eval_seconds)
    write_json(checkpoint.with_suffix(".json"), _plain(meta))
    return Trained(meta, experiment, actor)


def _plain(value: Any) -> Any:
    """``value`` with every non-JSON leaf (classes, paths, tensors) turned into a string."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return getattr(value, "__name__", None) or str(value)
