"""``herdsim train``: parameter-shared PPO over all drones on the ``aggregate`` task (point-mass backend).

``--algorithm`` picks what trains (:data:`ALGORITHMS`): ``ppo`` (this module, the default), ``bc``
(behaviour cloning of the shepherding scheme with DAgger, :mod:`herdsim.scripts.imitation`), or
``mappo``, ``ippo``, ``masac`` (BenchMARL on the native TorchRL env, :mod:`herdsim.scripts.marl`).

    herdsim train --seed 0 --max-minutes 25 --out results/train_ppo \
        --checkpoint assets/policies/ppo_aggregate.pt
    herdsim train --total-steps 4096 --sizes 4 --agents 8 --n-steps 128 --batch-size 256 --eval-seeds 2

Every drone is one PPO "environment" slot of Stable-Baselines3, all slots share one actor and one critic
(parameter sharing over drones and over swarm copies): SuperSuit's ``pettingzoo_env_to_vec_env_v1`` turns
the PettingZoo parallel env into a vector env with one slot per drone, ``ConcatVecEnv`` stacks copies
of it, and SB3's ``VecNormalize`` normalises observations and rewards. Why this stack: SB3's PPO is the
most used, best tested single-machine PPO; it runs on CPU PyTorch with no extra services; SuperSuit is
the PettingZoo authors' own adapter, so the env goes in unchanged. MAPPO (BenchMARL, TorchRL) would add a
centralised critic, but this task's team signals (connectivity, a shared episode end) are already in
every drone's reward and observation, and shared PPO is the standard strong baseline for such swarms.

**Wide batches** (the defaults): 640 slots, i.e. 32 swarms of 20, 200 steps each per update (128 000
samples, 4 epochs of 16 000-sample minibatches), the batch shape of BenchMARL's IPPO here. With the former
2 swarms × 256 steps and 10 epochs, PPO never beat standing still (score −7.9 and −2.2 on 20 seeds; README),
while these settings gave 0.34 in 25 minutes (one run, seed 0; which setting matters most is not separated).

One training choice, applied in a PettingZoo wrapper (:class:`TeamEpisode`), not in the env:
``--team-episode`` ends the episode for every drone when any drone is lost (collision, leaving the arena),
so a loss costs the whole swarm its future; off by default (each lost drone ends its own slot, as in IPPO),
since with it the early losses cut every episode short.

Curriculum over swarm size: one stage per entry of ``--sizes`` (default ``20``: none), each an equal share of
the steps. ``--agents`` slots per step stay constant (``agents / n`` swarm copies), and the learning rate falls
linearly over ``--total-steps``.

Files in ``--out``: ``progress.csv`` (SB3's log, one row per update: losses, KL, explained variance, and
``swarm/*``, the episodes that ended in the update), ``episodes.csv`` (every finished episode),
``learning_curve.png`` (redrawn as training goes), ``checkpoints/step_<k>.pt`` and the final actor at
``--checkpoint`` (weights only, :mod:`herdsim.controllers.learned`) with its ``.json`` metadata, and
``eval/`` (the harness on ``--eval-seeds`` seeds, learned vs shepherding).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import math
import os
import platform
import shlex
import time
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from herdsim.scripts.learning_curves import (
    CHECKPOINT_EVERY_HELP,
    CURVE_SEEDS_HELP,
    checkpoint_path,
    clear_curve,
    curve_seeds,
    curve_summary,
    score_checkpoints,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Args:
    """Settings of one training run (every field is a ``--flag``; see ``herdsim train --help``)."""

    total_steps: int = field(default=60_000_000, metadata={"help": "agent-steps (drone × control step)"})
    seed: int = field(default=0, metadata={"help": "seed of torch, numpy and the env copies"})
    sizes: tuple[int, ...] = field(default=(20,), metadata={
        "help": "curriculum: one stage per entry, an equal share of the steps each, in order"})
    agents: int = field(default=640, metadata={"help": "drone slots per step (a multiple of every size)"})
    episode_seconds: float = field(default=30.0, metadata={"help": "training episode length, s"})
    team_episode: bool = field(default=False, metadata={"help": "end the episode for all on any loss"})
    hidden: tuple[int, ...] = field(default=(64, 64), metadata={"help": "hidden widths of actor and critic"})
    learning_rate: float = field(default=3e-4, metadata={"help": "Adam step size at the start"})
    lr_floor: float = field(default=0.1, metadata={
        "help": "the step size falls linearly to this fraction of learning_rate at total_steps"})
    n_steps: int = field(default=200, metadata={"help": "steps per slot per update (rollout length)"})
    batch_size: int = field(default=16_000, metadata={"help": "minibatch size, samples"})
    n_epochs: int = field(default=4, metadata={"help": "passes over each rollout"})
    gamma: float = field(default=0.99, metadata={"help": "discount per control step"})
    gae_lambda: float = field(default=0.95, metadata={"help": "GAE λ"})
    clip_range: float = field(default=0.2, metadata={"help": "PPO clip ε"})
    ent_coef: float = field(default=0.0, metadata={"help": "entropy bonus weight"})
    alive_bonus: float | None = field(default=None, metadata={
        "help": "weight of the training reward's alive term (RewardParams.alive, default 1.0); at or above the "
                "penalty weights' sum (4.1 plus any --drift-weight) no live drone's step reward is negative, so "
                "leaving never pays"})
    drift_weight: float | None = field(default=None, metadata={
        "help": "weight of the training reward's drift team term (RewardParams.drift, default 0: the live "
                "drones' mean velocity against the target's; at 0.5 it did not keep PPO's swarms in place)"})
    speed_scale: float | None = field(default=None, metadata={
        "help": "velocity error at which the training reward's alignment and drift terms saturate, m/s "
                "(RewardParams.speed_scale, default 2.0; beyond it a faster swarm pays no more)"})
    anchored_target: bool = field(default=False, metadata={
        "help": "train on aggregate with the target centre held at the initial centroid (AggregateTask.anchored): "
                "cohesion then charges a swarm that wanders off as a group (it did not keep PPO's swarms in place)"})
    log_std_init: float = field(default=0.0, metadata={
        "help": "initial log standard deviation of the Gaussian actions (m/s²)"})
    max_minutes: float | None = field(default=None, metadata={"help": "stop training after this wall time"})
    threads: int = field(default=1, metadata={"help": "torch threads"})
    checkpoint_every: int = field(default=2_000_000, metadata={"help": CHECKPOINT_EVERY_HELP})
    curve_seeds: int = field(default=3, metadata={"help": CURVE_SEEDS_HELP})
    eval_seeds: int = field(default=20, metadata={"help": "harness evaluation seeds at the end (0: none)"})
    eval_sizes: tuple[int, ...] = field(default=(20,), metadata={"help": "swarm sizes of the evaluation"})
    out: str = field(default="results/train", metadata={"help": "output folder"})
    checkpoint: str | None = field(default=None, metadata={"help": "final actor (default: OUT/policy.pt)"})

    def __post_init__(self) -> None:
        from herdsim.controllers.base import check_range

        counts = ("total_steps", "agents", "n_steps", "batch_size", "n_epochs", "threads", "checkpoint_every")
        for name in counts:
            check_range("Args", name, getattr(self, name), 1)
        if not self.sizes or any(n < 2 or self.agents % n for n in self.sizes):
            raise ValueError(f"Args.sizes = {self.sizes} is invalid: each size must be >= 2 and divide "
                             f"agents = {self.agents}")
        check_range("Args", "gamma", self.gamma, 0.0, 1.0, high_open=True)
        check_range("Args", "lr_floor", self.lr_floor, 0.0, 1.0)
        check_range("Args", "curve_seeds", self.curve_seeds, 0)
        check_range("Args", "episode_seconds", self.episode_seconds, 0.0, low_open=True)
        for name in ("alive_bonus", "drift_weight"):
            if getattr(self, name) is not None:
                check_range("Args", name, getattr(self, name), 0.0)
        if self.speed_scale is not None:
            check_range("Args", "speed_scale", self.speed_scale, 0.0, low_open=True)
        from herdsim.envs.swarm_env import SwarmEnvConfig

        for n in {*self.sizes, *self.eval_sizes}:  # the env's own bounds (sizes, episode length), before training
            SwarmEnvConfig(backend="pointmass", task="aggregate", n_drones=n, episode_seconds=self.episode_seconds)


ALGORITHMS: dict[str, str] = {"ppo": "herdsim.scripts.train", "bc": "herdsim.scripts.imitation",
                              "mappo": "herdsim.scripts.marl:MappoArgs", "ippo": "herdsim.scripts.marl:IppoArgs",
                              "masac": "herdsim.scripts.marl:MasacArgs"}
"""``--algorithm`` → the module that trains it (``module`` or ``module:ArgsClass``): a frozen dataclass
``Args`` (or the named one; each field a flag) and ``train(args)``, whose result's ``meta`` is the
checkpoint's metadata. Flags of the same name share one option (same type); a flag that is not a field of
the chosen algorithm's ``Args`` is refused. ``mappo``, ``ippo``, ``masac``: BenchMARL
(:mod:`herdsim.scripts.marl`)."""


def settings_class(algorithm: str) -> type:
    """The ``Args`` dataclass of ``algorithm`` (a key of :data:`ALGORITHMS`)."""
    return getattr(training_module(algorithm), ALGORITHMS[algorithm].partition(":")[2] or "Args")


def training_module(algorithm: str):
    """The module whose ``train`` trains ``algorithm`` (a key of :data:`ALGORITHMS`)."""
    import importlib

    return importlib.import_module(ALGORITHMS[algorithm].partition(":")[0])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    import typing

    parser.add_argument("--algorithm", choices=tuple(ALGORITHMS), default="ppo",
                        help="what to train: ppo (SB3 PPO shared over drones), bc (behaviour cloning of the "
                             "shepherding scheme with DAgger), mappo, ippo, masac (BenchMARL) "
                             "(default: %(default)s)")
    options: dict[str, tuple[Any, str, list[str]]] = {}  # name -> (type hint, help, per-algorithm defaults)
    for algorithm in ALGORITHMS:
        cls = settings_class(algorithm)
        hints = typing.get_type_hints(cls)
        for f in fields(cls):
            hint, text, defaults = options.setdefault(f.name, (hints[f.name], f.metadata["help"], []))
            defaults.append(f"{algorithm}: {f.default}")
    for name, (hint, text, defaults) in options.items():
        flag, help_text = "--" + name.replace("_", "-"), f"{text} (default {'; '.join(defaults)})"
        kind = next((t for t in typing.get_args(hint) if t is not type(None)), hint)  # X | None -> X
        if typing.get_origin(hint) is tuple:
            parser.add_argument(flag, type=typing.get_args(hint)[0], nargs="+", default=None, help=help_text)
        elif hint is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        else:
            parser.add_argument(flag, type=kind, default=None, help=help_text)


def run(args: argparse.Namespace) -> int:
    from herdsim.envs.io import UserInputError, user_input

    settings = settings_class(args.algorithm)
    names = {f.name for f in fields(settings)}
    given = {k: v for k, v in vars(args).items() if v is not None and k in
             {f.name for a in ALGORITHMS for f in fields(settings_class(a))}}
    foreign = sorted(set(given) - names)
    if foreign:
        raise UserInputError(f"--{foreign[0].replace('_', '-')} is not a setting of --algorithm {args.algorithm}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in given.items()}
    with user_input():  # a bad flag value: one line; a ValueError of the training itself keeps its traceback
        chosen = settings(**values)
    meta = training_module(args.algorithm).train(chosen).meta
    print(json.dumps({k: meta[k] for k in ("checkpoint", "agent_steps", "wall_s", "evaluation", "final")
                      if k in meta}, indent=2))
    return 0


def command_line(args: Args) -> str:
    """The ``herdsim train`` command for ``args`` (flags that differ from the defaults)."""
    parts = ["herdsim", "train"]
    for f in fields(Args):
        value = getattr(args, f.name)
        if value == f.default:
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "--no-" + flag[2:])
        elif isinstance(value, tuple):
            parts += [flag, *map(str, value)]
        else:
            parts += [flag, str(value)]
    return " ".join(shlex.quote(p) for p in parts)


# ------------------------------------------------------------------------------------------------
# the environment: PettingZoo parallel env -> team episodes -> SuperSuit vector env -> SB3 VecEnv


class TeamEpisode(BaseParallelWrapper):
    """Training view of the swarm env: constant agents and, with ``team``, one shared episode end.

    Every possible agent is reported on every step. When a drone is lost (``team=True``) or the time
    limit is reached, every drone is done on that step (lost drones terminated, the others
    terminated too under ``team``, or truncated with ``"TimeLimit.truncated"`` for SB3's bootstrap),
    and SuperSuit's vector env resets the swarm. The first agent's info then carries an episode
    summary under ``"herd_episode"``.
    """

    def __init__(self, env, team: bool) -> None:
        super().__init__(env)
        self.team = team
        self._zero = np.zeros(env.observation_space(env.possible_agents[0]).shape, dtype=np.float32)
        self._return = 0.0

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = self.env.possible_agents[:]
        self._return = 0.0
        return obs, infos

    def step(self, actions):
        env = self.env
        obs, rewards, terms, truncs, infos = env.step({a: actions[a] for a in env.agents})
        n = len(self.possible_agents)
        self._return += sum(rewards.values()) / n
        lost = [a for a in terms if terms[a]]
        ended = bool(lost and self.team) or not env.agents or any(truncs.values())
        out_obs, out_rew, out_term, out_trunc, out_info = {}, {}, {}, {}, {}
        for a in self.possible_agents:
            live = a in obs
            out_obs[a] = obs[a] if live else self._zero
            out_rew[a] = rewards[a] if live else 0.0
            out_term[a] = (not live) or terms[a] or (ended and bool(lost) and self.team)
            out_trunc[a] = ended and not out_term[a]
            out_info[a] = infos.get(a, {})
            if out_trunc[a]:
                out_info[a]["TimeLimit.truncated"] = True
        if ended:
            final = next((infos[a]["metrics"] for a in infos if "metrics" in infos[a]), {})
            out_info[self.possible_agents[0]]["herd_episode"] = {
                "n": n, "seconds": env.core.time, "return": self._return, "lost": len(lost) + n - len(obs),
                "components": final.get("components", math.nan), "m1": final.get("m1", math.nan),
                "m2": final.get("m2", math.nan)}
            self.agents = []
        return out_obs, out_rew, out_term, out_trunc, out_info


def training_rewards(args: Args) -> dict[str, Any]:
    """The env config's reward fields for training: ``rewards`` (``RewardParams`` with ``--alive-bonus``,
    ``--drift-weight`` and ``--speed-scale``) and ``task_params`` (``AggregateTask(anchored=True)`` with
    ``--anchored-target``), each only where set (``{}``: the env's default reward)."""
    from herdsim.envs.benchmark.tasks import AggregateTask, RewardParams

    given = (("alive", args.alive_bonus), ("drift", args.drift_weight), ("speed_scale", args.speed_scale))
    weights = {name: value for name, value in given if value is not None}
    config: dict[str, Any] = {"rewards": RewardParams(**weights)} if weights else {}
    if args.anchored_target:
        config["task_params"] = AggregateTask(anchored=True)
    return config


def make_vec_env(n: int, copies: int, seeds: list[int], args: Args):
    """``copies`` swarms of ``n`` drones as one SB3 VecEnv with ``n × copies`` slots (not normalised)."""
    return sb3_vec_env(copies, seeds=seeds, team=args.team_episode, backend="pointmass",
                       task="aggregate", n_drones=n, episode_seconds=args.episode_seconds, **training_rewards(args))


def sb3_vec_env(copies: int, *, seed: int = 0, seeds: list[int] | None = None, team: bool = False,
                **config: Any):
    """``copies`` independent swarms as one Stable-Baselines3 VecEnv with one slot per drone (parameter sharing).

    Each copy is its own :class:`~herdsim.envs.pettingzoo_env.HerdParallelEnv` (``config``: the fields of
    ``SwarmEnvConfig``) seeded ``seed + i`` (or ``seeds[i]``), in :class:`TeamEpisode` (constant agents, one
    shared episode end) and SuperSuit's ``pettingzoo_env_to_vec_env_v1``. SuperSuit's own
    ``concat_vec_envs_v1`` copies one env, generator and all, so its copies fly the same episodes forever.
    """
    import supersuit as ss
    from supersuit.vector import ConcatVecEnv
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    from herdsim.envs.pettingzoo_env import HerdParallelEnv

    seeds = [seed + i for i in range(copies)] if seeds is None else list(seeds)
    if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1 or len(seeds) != copies:
        raise ValueError(f"copies = {copies!r} is invalid: give a whole number >= 1 (and as many seeds)")

    def factory(copy_seed: int):
        def make():
            penv = HerdParallelEnv(**config, seed=copy_seed)
            return ss.pettingzoo_env_to_vec_env_v1(TeamEpisode(penv, team))
        return make

    return SB3VecEnvWrapper(ConcatVecEnv([factory(s) for s in seeds]))


# ------------------------------------------------------------------------------------------------
# exporting the actor: SB3's policy net + action net + VecNormalize statistics -> MLPActor


def export_actor(model, vec_normalize, constant_var: float = 1e-6):
    """The deterministic actor of an SB3 ``PPO`` MlpPolicy as a :class:`~herdsim.controllers.learned.MLPActor`
    (the Gaussian's mean).


    Inputs that never varied in training (variance below ``constant_var``: the vertical velocity and the
    altitude error on point masses) are cut off: their first-layer weights are zeroed and their variance
    set to 1. The actions are unchanged on the training distribution, and on the MuJoCo backend a small
    altitude error is not blown up by a near-zero variance into a saturated input.

    Args:
        model: the trained PPO (policy ``net_arch=dict(pi=[...], vf=[...])``, tanh activations).
        vec_normalize: the ``VecNormalize`` it was trained under (observation statistics).
        constant_var: variance below which an input counts as constant.
    """
    import torch

    from herdsim.controllers.learned import MLPActor

    policy = model.policy
    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(policy.action_net)
    actor = MLPActor.for_weights(layers[0].in_features, layers[-1].out_features,
                                 [m.out_features for m in layers[:-1]], "tanh",
                                 obs_clip=float(vec_normalize.clip_obs), obs_eps=float(vec_normalize.epsilon))
    with torch.no_grad():
        for target, source in zip(actor.linear_layers, layers, strict=True):
            target.weight.copy_(source.weight)
            target.bias.copy_(source.bias)
        actor.obs_mean.copy_(torch.as_tensor(vec_normalize.obs_rms.mean, dtype=torch.float32))
        actor.obs_var.copy_(torch.as_tensor(vec_normalize.obs_rms.var, dtype=torch.float32))
        constant = actor.obs_var < constant_var
        actor.obs_var[constant] = 1.0
        actor.linear_layers[0].weight[:, constant] = 0.0
    return actor.eval()


# ------------------------------------------------------------------------------------------------
# logging: episodes, swarm metrics per update, checkpoints, the learning curve


class LinearDecay:
    """SB3 learning-rate schedule over the whole run (all curriculum stages): from ``lr`` at step 0 down to
    ``lr · floor`` at ``total`` agent-steps. SB3's own progress restarts with every ``learn`` call, so the
    callback sets :attr:`steps` instead."""

    def __init__(self, lr: float, total: int, floor: float) -> None:
        self.lr, self.total, self.floor, self.steps = lr, total, floor, 0

    def __call__(self, progress_remaining: float) -> float:
        return self.lr * max(self.floor, 1.0 - self.steps / self.total)


def save_actor(actor: Any, path: str | os.PathLike, **info: Any) -> Path:
    """Write ``actor`` (a :class:`~herdsim.controllers.learned.MLPActor`) as a weights-only checkpoint,
    atomically (a reader never sees a half-written file); ``info``: extra plain values stored with it."""
    import torch

    from herdsim.controllers.learned import checkpoint_payload
    from herdsim.envs.io import atomic_path

    with atomic_path(path) as tmp:
        torch.save(checkpoint_payload(actor, **info), tmp)
    return Path(path)


def make_callback(args: Args, out: Path, deadline: float | None, meta: dict[str, Any], schedule: LinearDecay):
    from stable_baselines3.common.callbacks import BaseCallback

    episode_fields = ("agent_steps", "n", "seconds", "return", "lost", "components", "m1", "m2")

    class SwarmLog(BaseCallback):
        """Collects episode summaries, logs ``swarm/*`` per update, saves checkpoints, stops at the
        deadline."""

        def __init__(self) -> None:
            super().__init__()
            self.episodes: list[dict[str, float]] = []
            self.next_checkpoint = args.checkpoint_every
            self.updates = 0
            self.start = time.perf_counter()
            self._fh = open(out / "episodes.csv", "w", newline="")  # noqa: SIM115 (closed at training end)
            self._csv = csv.DictWriter(self._fh, fieldnames=episode_fields)
            self._csv.writeheader()

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "herd_episode" in info:
                    row = {"agent_steps": self.num_timesteps, **info["herd_episode"]}
                    self.episodes.append(row)
                    self._csv.writerow(row)
            if self.num_timesteps >= self.next_checkpoint:
                self.next_checkpoint += args.checkpoint_every
                venv = self.model.get_env()
                save_actor(export_actor(self.model, venv), checkpoint_path(out, self.num_timesteps), **meta,
                           agent_steps=int(self.num_timesteps), wall_s=time.perf_counter() - self.start)
            return deadline is None or time.monotonic() < deadline

        def _on_rollout_end(self) -> None:
            schedule.steps = self.num_timesteps  # read by the update that follows
            self._fh.flush()
            if self.episodes:
                ep = self.episodes
                self.logger.record("swarm/episodes", len(ep))
                self.logger.record("swarm/return", float(np.mean([e["return"] for e in ep])))
                self.logger.record("swarm/seconds", float(np.mean([e["seconds"] for e in ep])))
                self.logger.record("swarm/intact", float(np.mean([e["lost"] == 0 for e in ep])))
                self.logger.record("swarm/one_group", float(np.mean([e["components"] == 1.0 for e in ep])))
                self.logger.record("swarm/m1", float(np.nanmean([e["m1"] for e in ep])) if any(
                    math.isfinite(e["m1"]) for e in ep) else math.nan)
                self.logger.record("swarm/m2", float(np.nanmean([e["m2"] for e in ep])) if any(
                    math.isfinite(e["m2"]) for e in ep) else math.nan)
                self.episodes = []
            self.updates += 1
            if self.updates % 20 == 0:
                draw_learning_curve(out)

        def _on_training_end(self) -> None:
            self._fh.flush()

        def close(self) -> None:
            self._fh.close()

    return SwarmLog()


CURVE_PANELS = {"seconds": "episode length [s]", "intact": "episodes without loss", "m2": "M2 at the end [m]",
                "reward": "reward per drone-second", "value_loss": "value loss"}


def draw_learning_curve(out: Path, window: int = 20) -> str | None:
    """``learning_curve.png``: episodes (dots) and their running mean over ``window`` episodes (line)
    against agent-steps, from ``episodes.csv``, and the value loss per update from ``progress.csv``.

    Returns None while no episode has finished.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from herdsim.scripts.figures import save

    episodes = _read_csv(out / "episodes.csv")
    if not episodes:
        return None
    steps = np.array([float(e["agent_steps"]) for e in episodes])
    seconds = np.array([float(e["seconds"]) for e in episodes])
    series = {"seconds": seconds, "intact": np.array([float(e["lost"]) == 0 for e in episodes], dtype=float),
              "m2": np.array([float(e["m2"]) for e in episodes]),
              "reward": np.array([float(e["return"]) for e in episodes]) / np.maximum(seconds, 1e-9)}
    updates = [r for r in _read_csv(out / "progress.csv") if r.get("train/value_loss")]
    fig, axes = plt.subplots(1, len(CURVE_PANELS), figsize=(2.8 * len(CURVE_PANELS), 2.5),
                             layout="constrained")
    for ax, (key, label) in zip(axes, CURVE_PANELS.items(), strict=True):
        if key == "value_loss":
            ax.plot([float(r["time/total_timesteps"]) for r in updates],
                    [float(r["train/value_loss"]) for r in updates], lw=0.8, color="tab:blue")
        else:
            keep = np.isfinite(series[key])
            x, y = steps[keep], series[key][keep]
            ax.plot(x, y, ".", ms=2, color="0.6")
            if y.size:
                k = min(window, y.size)
                running = np.convolve(y, np.ones(k), "valid") / k
                ax.plot(x[x.size - running.size:], running, lw=1.2, color="tab:blue")
        ax.set_xlabel("agent-steps", fontsize=7)
        ax.set_ylabel(label, fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("PPO shared over drones: aggregate task, point masses (dots: episodes; line: running mean)",
                 fontsize=8)
    return save(fig, out / "learning_curve.png")


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------------------------------------------
# training


def hardware() -> str:
    """CPU model, cores and torch threads, for the metadata."""
    import torch

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            model = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    threads = torch.get_num_threads()
    return f"{model}, {os.cpu_count()} cores, torch {torch.__version__} on {threads} thread(s)"


@dataclass(frozen=True, eq=False)
class Trained:
    """What :func:`train` returns.

    Attributes:
        meta: the metadata written beside the checkpoint (command, seed, wall time, hardware, evaluation).
        model: the SB3 ``PPO`` model.
        vec_normalize: the ``VecNormalize`` of the last stage (its observation statistics are in the actor).
    """

    meta: dict[str, Any]
    model: Any
    vec_normalize: Any


def train(args: Args) -> Trained:
    """Train, export the actor, evaluate it with the harness."""
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from herdsim.envs.io import ensure_writable_dir, write_json

    # seeding: python, numpy and torch (SB3's helper), then one seed per env copy from one SeedSequence
    torch.set_num_threads(args.threads)
    set_random_seed(args.seed)
    out = ensure_writable_dir(args.out)
    clear_curve(out)  # an earlier run's actors must not enter this run's score curve
    checkpoint = Path(args.checkpoint) if args.checkpoint else out / "policy.pt"
    copies = [args.agents // n for n in args.sizes]
    env_seeds = np.random.SeedSequence(args.seed).generate_state(sum(copies)).tolist()
    meta: dict[str, Any] = {
        "command": command_line(args), "seed": args.seed, "task": "aggregate", "backend": "pointmass",
        "algorithm": "PPO, parameters shared over drones (stable-baselines3 "
                     f"{stable_baselines3.__version__}, SuperSuit vector env, VecNormalize)",
        "args": {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(args).items()},
        "hardware": hardware(),
    }
    deadline = None if args.max_minutes is None else time.monotonic() + 60.0 * args.max_minutes
    logger = configure(str(out), ["csv"])
    schedule = LinearDecay(args.learning_rate, args.total_steps, args.lr_floor)
    callback = make_callback(args, out, deadline, meta, schedule)
    start = time.perf_counter()
    model, venv, stages = None, None, []
    # curriculum: an equal share of the steps per swarm size, the same number of slots throughout
    for stage, n in enumerate(args.sizes):
        first = sum(copies[:stage])
        with warnings.catch_warnings():  # SB3 asks each VecEnv for a render_mode; SuperSuit's has none
            warnings.filterwarnings("ignore", message="The `render_mode` attribute is not defined")
            vec = make_vec_env(n, copies[stage], env_seeds[first:first + copies[stage]], args)
            stage_env = VecNormalize(vec, gamma=args.gamma, clip_obs=10.0)
        if venv is not None:  # carry the running statistics over
            stage_env.obs_rms, stage_env.ret_rms = venv.obs_rms, venv.ret_rms
        venv = stage_env
        if model is None:
            model = PPO("MlpPolicy", venv, learning_rate=schedule, n_steps=args.n_steps,
                        batch_size=args.batch_size, n_epochs=args.n_epochs, gamma=args.gamma,
                        gae_lambda=args.gae_lambda, clip_range=args.clip_range, ent_coef=args.ent_coef,
                        policy_kwargs={"net_arch": {"pi": list(args.hidden), "vf": list(args.hidden)},
                                       "activation_fn": torch.nn.Tanh, "log_std_init": args.log_std_init},
                        device="cpu", seed=None, verbose=0)
            model.set_logger(logger)
        else:
            model.set_env(venv)
        log.info("stage %d: n = %d, %d copies, %d agent-steps", stage, n, copies[stage],
                 args.total_steps // len(args.sizes))
        model.learn(args.total_steps // len(args.sizes), callback=callback, reset_num_timesteps=False)
        stages.append({"n": n, "copies": copies[stage], "until_agent_steps": int(model.num_timesteps)})
        if deadline is not None and time.monotonic() >= deadline:
            log.info("stopped at the %.0f-minute limit after %d agent-steps", args.max_minutes,
                     model.num_timesteps)
            break
    callback.close()
    wall = time.perf_counter() - start
    draw_learning_curve(out)
    actor = export_actor(model, venv)
    meta.update(agent_steps=int(model.num_timesteps), wall_s=wall, stages=stages,
                parameters=actor.n_parameters(), checkpoint=str(checkpoint))
    save_actor(actor, checkpoint, **meta)
    final = checkpoint_path(out, model.num_timesteps)
    if not final.exists():  # the final actor ends the score curve
        save_actor(actor, final, **meta)
    if args.curve_seeds:
        n = args.sizes[-1]
        curve = score_checkpoints(out, "aggregate", n, curve_seeds(args.curve_seeds), args.episode_seconds,
                                  title=f"PPO (SB3): aggregate, n = {n}: score of the saved actors")
        meta["score_curve"] = curve_summary(curve)
    if args.eval_seeds:
        meta["evaluation"] = evaluate(checkpoint, "aggregate", args.eval_sizes, args.eval_seeds, out / "eval")
    write_json(checkpoint.with_suffix(".json"), meta)
    venv.close()
    return Trained(meta, model, venv)


def evaluate(checkpoint: Path, task: str, sizes: tuple[int, ...], seeds: int, out: Path,
             episode_seconds: float | None = None) -> list[dict[str, Any]]:
    """A trained actor against ``shepherding`` and ``idle`` through the harness (point masses; seeds from
    1000, away from the training worlds' seeds): the leaderboard's entries, with the normalised score."""
    from herdsim.envs.io import write_text
    from herdsim.scripts.bench.execution import run_grid
    from herdsim.scripts.bench.grid import EpisodeOptions, Grid
    from herdsim.scripts.bench.leaderboard import leaderboard, leaderboard_markdown

    grid = Grid(policies=(f"learned:{checkpoint}", "shepherding", "idle"), tasks=(task,), sizes=tuple(sizes),
                seeds=tuple(range(1000, 1000 + seeds)), options=EpisodeOptions(episode_seconds=episode_seconds))
    report = run_grid(grid, out, workers=1, progress=False, force=True)
    board = leaderboard(report.rows, grid)
    write_text(out / "leaderboard.md", leaderboard_markdown(board))
    keep = ("policy", "n", "seeds", "score", "score_ci", "success", "success_count", "fragmented", "collisions",
            "m1", "m1_ci", "m2", "m2_ci", "return")
    return [{k: e[k] for k in keep if k in e} for e in board]
