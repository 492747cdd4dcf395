"""``herdsim train --algorithm bc``: behaviour cloning of the shepherding scheme, with DAgger relabelling.

    herdsim train --algorithm bc --seed 0 --out results/train_bc/seed0 \
        --checkpoint assets/policies/bc_aggregate.pt
    herdsim train --algorithm bc --iterations 2 --worlds 2 --n-drones 4 --episode-seconds 1 --updates 20

The expert is :class:`~herdsim.controllers.policies.ShepherdingPolicy`, which computes the shepherding law
(eq. 12) from each drone's 41-value local observation alone, so the law is an exact function of what the
learner sees and cloning it is a regression problem. Plain cloning drifts: the learner's small errors take
the swarm to states the expert never visits. DAgger (Ross, Gordon & Bagnell 2011) fixes that:

1. iteration 0: the expert flies ``worlds`` swarms of the batched core (:class:`~herdsim.envs.core.SwarmCore`,
   no loop over drones or worlds); every live drone's observation at every ``stride``-th step is stored
   with the expert's action on it, clipped to the action box (what the env would fly);
2. iteration i ≥ 1: a share ``beta_decay^i`` of the worlds is flown by the expert, the others by the
   learner; every visited observation is labelled with the expert's action and added to the data set;
3. after each collection the actor is refitted (warm start, ``updates`` Adam steps on minibatches drawn
   from the whole aggregate, mean squared action error).

The actor is :class:`~herdsim.controllers.learned.MLPActor` (its observation normaliser is fitted once, on
the expert's data; inputs that never vary there, the vertical velocity and altitude error on point masses,
get variance 1 and zero first-layer weights, so on MuJoCo their small values do not feed random weights),
saved weights-only with :func:`herdsim.scripts.train.save_actor`: it loads with
:func:`~herdsim.controllers.learned.load_policy` and runs in ``herdsim bench`` as ``learned:<path>`` (the
shipped one as ``bc``).

After each fit the learner alone flies ``eval_seeds`` held-out episodes (seeds 1000, 1001, …; the expert and
``idle`` fly the same ones once, as references). Files in ``--out``: ``progress.csv`` (one row per
iteration: agent-steps, wall time, the training loss, the on-policy loss, i.e. the squared error against
the expert on the learner's own evaluation states, and the evaluation's swarm metrics), ``references.json``
(expert and idle on the evaluation seeds), ``learning_curve.png``, ``checkpoints/step_<agent-steps>.pt`` (one
per round) and the final actor at ``--checkpoint`` with its ``.json`` metadata.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
import shlex
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from herdsim.scripts.learning_curves import CURVE_SEEDS_HELP, curve_seeds, curve_summary

log = logging.getLogger(__name__)

EVAL_SEED = 1000
"""First evaluation seed (away from the training worlds' seeds, which come from the run's SeedSequence)."""


@dataclass(frozen=True)
class Args:
    """Settings of one imitation run (every field is a ``--flag`` of ``herdsim train --algorithm bc``)."""

    seed: int = field(default=0, metadata={"help": "seed of torch, numpy and the training worlds"})
    n_drones: int = field(default=20, metadata={"help": "swarm size of training and evaluation"})
    worlds: int = field(default=16, metadata={"help": "swarms flown at once per collection (batched core)"})
    episode_seconds: float = field(default=30.0, metadata={"help": "episode length, s"})
    iterations: int = field(default=8, metadata={"help": "collect-and-fit rounds (round 0: the expert alone)"})
    beta_decay: float = field(default=0.5, metadata={
        "help": "share of worlds the expert flies in round i: beta_decay^i (0: the learner alone after round 0)"})
    stride: int = field(default=5, metadata={"help": "keep every stride-th control step of each rollout"})
    hidden: tuple[int, ...] = field(default=(128, 128), metadata={"help": "hidden widths of the actor"})
    activation: str = field(default="tanh", metadata={"help": "hidden activation (tanh or relu)"})
    learning_rate: float = field(default=1e-3, metadata={"help": "Adam step size"})
    batch_size: int = field(default=4096, metadata={"help": "minibatch size, samples"})
    updates: int = field(default=600, metadata={"help": "Adam steps per round"})
    eval_seeds: int = field(default=8, metadata={"help": "held-out episodes flown by the learner per round"})
    curve_seeds: int = field(default=3, metadata={"help": CURVE_SEEDS_HELP})
    max_minutes: float | None = field(default=None, metadata={"help": "stop after the round that passes this"})
    threads: int = field(default=1, metadata={"help": "torch threads"})
    out: str = field(default="results/train_bc", metadata={"help": "output folder"})
    checkpoint: str | None = field(default=None, metadata={"help": "final actor (default: OUT/policy.pt)"})

    def __post_init__(self) -> None:
        from herdsim.controllers.base import check_choice, check_range
        from herdsim.controllers.learned import ACTIVATIONS

        for name in ("worlds", "iterations", "stride", "batch_size", "updates", "threads"):
            check_range("Args", name, getattr(self, name), 1)
        check_range("Args", "eval_seeds", self.eval_seeds, 0)
        check_range("Args", "curve_seeds", self.curve_seeds, 0)
        check_range("Args", "beta_decay", self.beta_decay, 0.0, 1.0)
        check_range("Args", "learning_rate", self.learning_rate, 0.0, low_open=True)
        check_choice("Args", "activation", self.activation, tuple(ACTIVATIONS))
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"Args.hidden = {self.hidden} is invalid: give one or more widths >= 1")
        self.config()  # the env's own bounds (swarm size, episode length), before training

    def config(self):
        """The training and evaluation env: point masses, ``aggregate``, the task's default layout."""
        from herdsim.envs.swarm_env import SwarmEnvConfig

        return SwarmEnvConfig(backend="pointmass", task="aggregate", n_drones=self.n_drones,
                              episode_seconds=self.episode_seconds)


def command_line(args: Args) -> str:
    """The ``herdsim train --algorithm bc`` command for ``args`` (flags that differ from the defaults)."""
    parts = ["herdsim", "train", "--algorithm", "bc"]
    for f in fields(Args):
        value = getattr(args, f.name)
        if value != f.default:
            flag = "--" + f.name.replace("_", "-")
            parts += [flag, *map(str, value)] if isinstance(value, tuple) else [flag, str(value)]
    return " ".join(shlex.quote(p) for p in parts)


# ------------------------------------------------------------------------------------------------
# rollouts on the batched core


@dataclass(frozen=True, eq=False)
class Rollout:
    """What one batched rollout gives.

    Attributes:
        obs: ``(k, obs_dim)`` float32, live drones' observations at the kept steps.
        expert: ``(k, act_dim)`` float32, the expert's actions on them (clipped to the action box).
        agent_steps: drone-steps simulated (live drones × control steps).
        final: one dict per world of the swarm metrics at the episode end (``metrics.snapshot``), with
            ``lost`` (drones lost) and ``collisions`` added.
    """

    obs: np.ndarray
    expert: np.ndarray
    agent_steps: int
    final: list[dict[str, float]]


def rollout(core, expert: Callable[[np.ndarray], np.ndarray], learner: Callable[[np.ndarray], np.ndarray] | None,
            by_expert: np.ndarray, seeds: list[int], stride: int) -> Rollout:
    """One episode in each of ``core``'s worlds; world w is flown by the expert where ``by_expert[w]``, else
    by ``learner``; every kept observation is labelled by the expert.

    Args:
        core: a :class:`~herdsim.envs.core.SwarmCore` of B worlds.
        expert: ``(k, obs_dim)`` → ``(k, act_dim)`` actions (the scripted law).
        learner: the same call shape, or None (only if ``by_expert`` is all True).
        by_expert: ``(B,)`` bool.
        seeds: B episode seeds.
        stride: keep every stride-th step (the first is step 0).
    """
    b, n = core.n_worlds, core.n
    low, high = core.action_low, core.action_high
    obs, _ = core.reset([np.random.default_rng(s) for s in seeds])
    alive = core.alive.copy()
    kept_obs, kept_act = [], []
    lost, collisions, agent_steps = np.zeros(b, dtype=np.int64), np.zeros(b, dtype=np.int64), 0
    flat_expert = np.repeat(by_expert, n)
    for t in range(core.max_steps):
        flat = obs.reshape(b * n, -1)
        label = np.clip(expert(flat), low, high).astype(np.float32)
        action = label if learner is None or flat_expert.all() else np.where(flat_expert[:, None], label,
                                                                                 learner(flat))
        if t % stride == 0:
            rows = alive.reshape(-1)
            kept_obs.append(flat[rows])
            kept_act.append(label[rows])
        agent_steps += int(alive.sum())
        step = core.step(action.reshape(b, n, -1))
        lost += step.terminated.sum(axis=1)
        collisions += step.causes["collision"].sum(axis=1)
        obs, alive = step.obs, core.alive.copy()
        if step.ended.any():  # the time limit (all worlds at once), or a world with no drone left
            break
    final = [{**core.metrics(w), "lost": float(lost[w]), "collisions": float(collisions[w])} for w in range(b)]
    return Rollout(np.concatenate(kept_obs), np.concatenate(kept_act), agent_steps, final)


def summary(final: list[dict[str, float]]) -> dict[str, float]:
    """Means over episodes of the end-of-episode metrics (NaN where no episode defines one)."""
    keys = ("m1", "m2", "components", "lost", "collisions")
    out = {}
    for k in keys:
        values = [e[k] for e in final if k in e]
        out[k] = float(np.mean(values)) if values else math.nan
    out["one_group"] = float(np.mean([e.get("components") == 1.0 and e["lost"] == 0 for e in final]))
    return out


# ------------------------------------------------------------------------------------------------
# the actor and its fit


def new_actor(args: Args, obs: np.ndarray, act_dim: int, constant_var: float = 1e-6):
    """A fresh :class:`~herdsim.controllers.learned.MLPActor` whose normaliser holds the statistics of
    ``obs`` (``(k, obs_dim)``); inputs with variance below ``constant_var`` are cut off (variance 1, zero
    first-layer weights: their gradients stay zero while they do not vary)."""
    import torch

    from herdsim.controllers.learned import MLPActor

    actor = MLPActor(obs.shape[1], act_dim, args.hidden, args.activation)
    mean, var = obs.astype(np.float64).mean(axis=0), obs.astype(np.float64).var(axis=0)
    constant = var < constant_var
    var[constant] = 1.0
    with torch.no_grad():
        actor.obs_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        actor.obs_var.copy_(torch.as_tensor(var, dtype=torch.float32))
        actor.linear_layers[0].weight[:, torch.as_tensor(constant)] = 0.0
    return actor


def fit(actor, optimiser, obs: np.ndarray, act: np.ndarray, updates: int, batch_size: int,
        rng: np.random.Generator) -> float:
    """``updates`` Adam steps of the mean squared action error on minibatches drawn (with replacement) from
    ``(obs, act)``; returns the mean loss of the last tenth of the steps, (m/s²)²."""
    import torch

    actor.train()
    x, y = torch.from_numpy(obs), torch.from_numpy(act)
    losses = []
    for _ in range(updates):
        pick = torch.from_numpy(rng.integers(0, x.shape[0], min(batch_size, x.shape[0])))
        loss = torch.mean((actor(x[pick]) - y[pick]) ** 2)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    actor.eval()
    return float(np.mean(losses[-max(1, updates // 10):]))


def as_policy(actor) -> Callable[[np.ndarray], np.ndarray]:
    """``(k, obs_dim)`` float32 → ``(k, act_dim)`` float32 actions of ``actor`` (no gradients)."""
    import torch

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))).numpy()
    return act


# ------------------------------------------------------------------------------------------------
# training


@dataclass(frozen=True, eq=False)
class Trained:
    """What :func:`train` returns: ``meta`` (written beside the checkpoint), the ``actor`` and the
    per-round ``progress`` rows (as in ``progress.csv``)."""

    meta: dict[str, Any]
    actor: Any
    progress: list[dict[str, float]]


COUNTS = ("iteration", "agent_steps", "samples")
"""Columns of ``progress.csv`` that hold whole numbers."""

PROGRESS_FIELDS = ("iteration", "agent_steps", "wall_s", "samples", "beta", "train_loss", "onpolicy_loss",
                   "m1", "m2", "components", "lost", "collisions", "one_group")


def train(args: Args) -> Trained:
    """DAgger on the shepherding expert (see the module docstring); returns the final actor and its record."""
    import torch

    from herdsim.controllers.policies import shepherding_policy
    from herdsim.envs.core import SwarmCore
    from herdsim.envs.io import ensure_writable_dir, write_json
    from herdsim.scripts.learning_curves import checkpoint_path, clear_curve
    from herdsim.scripts.train import hardware, save_actor

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    out = ensure_writable_dir(args.out)
    clear_curve(out)  # an earlier run's rounds must not enter this run's score curve
    checkpoint = Path(args.checkpoint) if args.checkpoint else out / "policy.pt"
    config = args.config()
    expert = shepherding_policy(config.spec)
    core = SwarmCore(config, n_worlds=args.worlds)
    world_seeds = np.random.SeedSequence(args.seed).generate_state(args.worlds * args.iterations).tolist()
    meta: dict[str, Any] = {
        "command": command_line(args), "seed": args.seed, "task": "aggregate", "backend": "pointmass",
        "algorithm": "bc", "description": "behaviour cloning of the shepherding scheme from the observation, "
                                          "DAgger relabelling (expert share beta_decay^i)",
        "args": {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(args).items()},
        "hardware": hardware(),
    }
    evaluation = None
    if args.eval_seeds:
        evaluation = SwarmCore(config, n_worlds=args.eval_seeds)
        eval_seeds = list(range(EVAL_SEED, EVAL_SEED + args.eval_seeds))
        everyone = np.ones(args.eval_seeds, dtype=bool)
        idle = lambda obs: np.zeros((obs.shape[0], core.act_dim), dtype=np.float32)  # noqa: E731
        references = {name: summary(rollout(evaluation, policy, None, everyone, eval_seeds, args.stride).final)
                      for name, policy in (("shepherding", expert), ("idle", idle))}
        write_json(out / "references.json", {"seeds": eval_seeds, **references})
    deadline = None if args.max_minutes is None else time.monotonic() + 60.0 * args.max_minutes
    start = time.perf_counter()
    data_obs: list[np.ndarray] = []
    data_act: list[np.ndarray] = []
    actor = optimiser = None
    progress: list[dict[str, float]] = []
    agent_steps = 0
    for i in range(args.iterations):
        beta = 1.0 if i == 0 else args.beta_decay ** i
        by_expert = np.arange(args.worlds) < round(beta * args.worlds)
        seeds = world_seeds[i * args.worlds:(i + 1) * args.worlds]
        batch = rollout(core, expert, None if actor is None else as_policy(actor), by_expert, seeds, args.stride)
        agent_steps += batch.agent_steps
        data_obs.append(batch.obs)
        data_act.append(batch.expert)
        if actor is None:
            actor = new_actor(args, batch.obs, core.act_dim)
            optimiser = torch.optim.Adam(actor.parameters(), lr=args.learning_rate)
        train_loss = fit(actor, optimiser, np.concatenate(data_obs), np.concatenate(data_act), args.updates,
                         args.batch_size, rng)
        row: dict[str, float] = {"iteration": i, "agent_steps": agent_steps, "samples": sum(map(len, data_obs)),
                                 "beta": beta, "train_loss": train_loss}
        if evaluation is not None:
            ev = rollout(evaluation, expert, as_policy(actor), ~everyone, eval_seeds, args.stride)
            row["onpolicy_loss"] = float(np.mean((as_policy(actor)(ev.obs) - ev.expert) ** 2))
            row.update(summary(ev.final))
        row["wall_s"] = time.perf_counter() - start
        progress.append(row)
        write_progress(out, progress)
        save_actor(actor, checkpoint_path(out, agent_steps), **meta, agent_steps=agent_steps, iteration=i,
                   wall_s=row["wall_s"])
        log.info("round %d: %d agent-steps, %.0f s, loss %.2e, %s", i, agent_steps, row["wall_s"], train_loss,
                 {k: round(row[k], 3) for k in ("onpolicy_loss", "m2", "lost") if k in row})
        if deadline is not None and time.monotonic() >= deadline:
            log.info("stopped at the %.1f-minute limit after round %d", args.max_minutes, i)
            break
    wall = time.perf_counter() - start
    meta.update(agent_steps=agent_steps, wall_s=wall, iterations=len(progress), parameters=actor.n_parameters(),
                checkpoint=str(checkpoint), final=progress[-1])
    if evaluation is not None:
        meta["references"] = references
        draw_learning_curve(out, progress, references)
    save_actor(actor, checkpoint, **meta)
    if args.curve_seeds:
        progress = score_curve(out, curve_seeds(args.curve_seeds), plot=evaluation is not None)
        meta["score_curve"] = curve_summary(progress)
    write_json(checkpoint.with_suffix(".json"), meta)
    return Trained(meta, actor, progress)


def write_progress(out: Path, rows: list[dict[str, float]], columns: tuple[str, ...] = PROGRESS_FIELDS) -> None:
    """``out/progress.csv`` (atomically), one row per round."""
    from herdsim.envs.io import atomic_path

    with atomic_path(out / "progress.csv") as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(rows)


def draw_learning_curve(out: Path, progress: list[dict[str, float]], references: dict[str, dict[str, float]],
                        path: Path | None = None) -> str:
    """``learning_curve.png``: losses and the evaluation's M2 and lost drones per round, against agent-steps
    (top row) and wall time (bottom row); the expert's and idle's M2 on the same seeds as lines. With a
    ``score`` in the rows (:func:`score_curve`), a fourth panel shows the harness's normalised score."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from herdsim.scripts.figures import save

    scored = all(math.isfinite(p.get("score", math.nan)) for p in progress)
    fig, axes = plt.subplots(2, 3 + scored, figsize=(3.0 * (3 + scored), 5.0), layout="constrained")
    for row, (xkey, xlabel) in zip(axes, (("agent_steps", "agent-steps"), ("wall_s", "wall time [s]")), strict=True):
        x = [p[xkey] for p in progress]
        row[0].semilogy(x, [p["train_loss"] for p in progress], "o-", ms=3, label="training (aggregate)")
        row[0].semilogy(x, [p["onpolicy_loss"] for p in progress], "s-", ms=3, label="on the learner's states")
        row[0].set_ylabel("imitation loss [(m/s²)²]", fontsize=7)
        row[0].legend(fontsize=6)
        row[1].plot(x, [p["m2"] for p in progress], "o-", ms=3, color="tab:blue", label="bc")
        for name, style in (("shepherding", "--"), ("idle", ":")):
            row[1].axhline(references[name]["m2"], ls=style, color="0.3", lw=1, label=name)
        row[1].set_ylabel("M2 at the end [m]", fontsize=7)
        row[1].legend(fontsize=6)
        row[2].plot(x, [p["lost"] for p in progress], "o-", ms=3, color="tab:red")
        row[2].set_ylabel("drones lost per episode", fontsize=7)
        if scored:
            row[3].plot(x, [p["score"] for p in progress], "o-", ms=3, color="tab:green")
            for level, style in ((1.0, "--"), (0.0, ":")):
                row[3].axhline(level, ls=style, color="0.3", lw=1)
            row[3].set_ylabel("normalised score (harness)", fontsize=7)
        for ax in row:
            ax.set_xlabel(xlabel, fontsize=7)
            ax.tick_params(labelsize=6)
    fig.suptitle("Behaviour cloning + DAgger of the shepherding scheme: aggregate, point masses (each round's "
                 "learner alone on held-out seeds; score: 1 = shepherding, 0 = idle)", fontsize=8)
    return save(fig, path or out / "learning_curve.png")


def score_curve(out: str | Path, seeds: tuple[int, ...] = curve_seeds(3), workers: int = 1,
                plot: bool = True) -> list[dict[str, float]]:
    """Every round's checkpoint of the run in ``out`` through the harness
    (:func:`~herdsim.scripts.learning_curves.score_checkpoints`: point-mass ``aggregate`` at the run's size
    and episode length, on ``seeds``): the mean normalised score of each round is added to ``progress.csv``
    (column ``score``, with ``score_seeds``) and to the learning curve (redrawn unless ``plot`` is False).

    Returns:
        The progress rows with ``score``.
    """
    import json

    from herdsim.controllers.learned import load_actor
    from herdsim.scripts.learning_curves import saved_checkpoints, score_checkpoints

    out = Path(out)
    with open(out / "progress.csv", newline="") as fh:
        progress = [{k: int(float(v)) if k in COUNTS else float(v) for k, v in row.items() if v != ""}
                    for row in csv.DictReader(fh)]
    run = load_actor(saved_checkpoints(out)[0][2])[1]["args"]  # the run's settings, stored in every checkpoint
    curve = score_checkpoints(out, "aggregate", int(run["n_drones"]), seeds, float(run["episode_seconds"]),
                              workers, plot=False)
    score = {int(r["agent_steps"]): r["score"] for r in curve}
    for p in progress:
        p["score"], p["score_seeds"] = score[int(p["agent_steps"])], len(seeds)
    write_progress(out, progress, (*PROGRESS_FIELDS, "score", "score_seeds"))
    if plot:
        settings = json.loads((out / "references.json").read_text())
        draw_learning_curve(out, progress, {k: settings[k] for k in ("shepherding", "idle")})
    return progress


def draw_seed_curves(runs: dict[str, str | Path], path: str | Path) -> str:
    """One figure of the normalised score per round (:func:`score_curve` must have run in each folder)
    against agent-steps and against wall time, one line per training run (``runs``: label → folder)."""
    from herdsim.scripts.learning_curves import draw_score_curves

    return draw_score_curves(runs, path, "bc (DAgger) on aggregate, point masses, n = 20: score per round "
                                         "(1 = shepherding, 0 = idle)")
