"""One cell: the policy by name and one episode of the env core, summarised as a flat row."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from herdsim.controllers.policies import (
    SCRIPTED_POLICIES,
    Policy,
    RandomPolicy,
    SwarmView,
    reads_view,
    scripted_policy,
)
from herdsim.envs.benchmark import metrics
from herdsim.envs.benchmark.score import episode_cost
from herdsim.envs.core import SingleWorldCore
from herdsim.scripts.bench.grid import (
    DEFAULT_SCENARIO,
    LEARNED_PREFIX,
    ROW_FIELDS,
    Cell,
    EpisodeOptions,
    _learned,
    check_policy_name,
)


class IdlePolicy:
    """Zero acceleration for every drone: the swarm keeps its start (the do-nothing floor)."""

    name = "idle"

    def __init__(self, n: int, act_dim: int) -> None:
        self.n, self.act_dim = n, act_dim

    def reset(self, view: SwarmView | None = None) -> None:
        """Stateless."""

    def __call__(self, obs: np.ndarray, view: SwarmView | None = None) -> np.ndarray:
        return np.zeros((self.n, self.act_dim), dtype=np.float32)


def make_policy(name: str, core: SingleWorldCore, seed: int) -> Policy:
    """A fresh policy by name for an episode of ``core``.

    Args:
        name: one of :data:`BASE_POLICIES` or ``learned:<path>``.
        core: the env core (its action box and size).
        seed: the episode seed (the random policy draws from its own generator derived from it).
    """
    check_policy_name(name)
    if name in SCRIPTED_POLICIES:
        return scripted_policy(name, core.config.spec)  # the env's r_s and sectors, never other ones
    if name == "random":
        rng = np.random.default_rng([seed, 0x5EED])
        return RandomPolicy(core.action_low, core.action_high, core.n, rng)
    if name == "idle":
        return IdlePolicy(core.n, core.act_dim)
    learned = _learned(name)
    path = learned.shipped_path(name) if name in learned.SHIPPED else Path(name[len(LEARNED_PREFIX):])
    return learned.load_policy(path, name)


# ------------------------------------------------------------------------------------------------
# one cell


def run_cell(cell: Cell, options: EpisodeOptions, video: str | os.PathLike | None = None,
             video_fps: float = 25.0, policy: Policy | None = None) -> dict[str, Any]:
    """Run one episode and summarise it as a flat row (keys :data:`ROW_FIELDS`).

    Results (NaN where undefined):

    - ``return``: the episode's reward summed over steps, per drone (team mean; lost drones add 0).
    - ``m1``, ``m2``, ``m3``, ``components``, ``void``, ``min_distance``, ``negotiation_pos_error``: the
      :func:`herdsim.envs.benchmark.metrics.snapshot` of the live drones at the end (horizontal, swarm units).
    - ``m2_mean``, ``m1_mean``: the means of M2 and M1 over the metric samples (every ``options.sample_seconds``
      and at the end): how fast and how far the swarm compacts and evens out; ``separation_mean``: the mean
      over the samples and the live drones of the reward's separation penalty clip((d_safe − d_i)/d_safe, 0, 1).
    - ``min_distance_episode``: the smallest horizontal distance between two live drones at any step.
    - ``collisions``: drones lost to collisions; ``failed``: drones lost to their scheduled failure;
      ``lost``: drones lost to any cause (failures included); ``alive``: left.
    - ``success``: 1 when no drone was lost other than by a failure and the live swarm ends as one
      connected component, else 0; ``fragmented``: 1 when it ends in more than one component.
    - ``settle_time``: first time after which M2 stays within ``settle_tolerance`` of its final value.
    - ``tracking_error``: ‖centroid − p_ref‖ at the end (tasks with a reference); ``_mean``: its mean
      over the samples.
    - ``steps``, ``sim_seconds``, ``wall_s``: control steps, simulated and wall-clock seconds.
    - ``cost``: the episode cost C of :mod:`herdsim.envs.benchmark.score` (NaN for tasks without a score);
      ``idle_cost``, ``shepherding_cost`` and ``score`` are NaN here: :func:`~herdsim.scripts.bench.scoring.
      attach_scores` fills them from the cell's reference episodes.

    Args:
        cell: what to run.
        options: the grid's shared settings.
        video: write an mp4 of the episode here (None: no rendering).
        video_fps: frames per simulated second of the video.
        policy: run this policy object instead of the one ``cell.policy`` names (which then only labels the
            row): a policy that is not registered by name, e.g. one being trained, on the harness's own
            episode loop.
    """
    start = time.perf_counter()
    core = SingleWorldCore(cell.config(options))
    try:
        obs, _ = core.reset(np.random.default_rng(cell.seed))
        policy = make_policy(cell.policy, core, cell.seed) if policy is None else policy
        policy.reset(core.view(measured=True))  # with sensing noise, state-based laws see measured states
        needs_view = reads_view(policy)
        sample_every = max(1, round(options.sample_seconds * options.control_rate_hz))
        frame_every = max(1, round(options.control_rate_hz / video_fps))
        samples = [_sample(core)]
        total, collisions, failed, lost = 0.0, 0, 0, 0
        closest = _closest(core.view().positions, core.alive)
        with _video_writer(video, options.control_rate_hz / frame_every) as writer, _one_torch_thread():
            if writer is not None:
                writer.append(core.render())
            while True:
                step = core.step(policy(obs, core.view(measured=True) if needs_view else None))
                obs = step.obs
                total += float(step.reward[step.acted].sum()) / core.n
                collisions += int(step.causes["collision"].sum())
                failed += int(step.causes["failure"].sum())
                lost += int(step.terminated.sum())
                ctx = core.context
                if step.terminated.any():  # the step's graph has lost the terminated drones' edges
                    closest = min(closest, _closest(ctx.positions, ctx.acted))
                elif ctx.graph.distance.size:
                    closest = min(closest, float(ctx.graph.distance.min()))
                ended = step.truncated or not core.alive.any()
                if core.steps % sample_every == 0 or ended:
                    samples.append(_sample(core))
                if writer is not None and (core.steps % frame_every == 0 or ended):
                    writer.append(core.render())
                if ended:
                    break
        final = core.metrics() if core.alive.sum() >= 2 else {}
    finally:
        core.close()
    times, m2, track, m1, separation = (np.array(column, dtype=float) for column in zip(*samples, strict=True))
    components = final.get("components", math.nan)
    row: dict[str, Any] = {"key": cell.key, **asdict(cell), "scenario": cell.scenario or DEFAULT_SCENARIO}
    row.update({name: float(final.get(name, math.nan)) for name in
                ("m1", "m2", "m3", "components", "void", "min_distance", "negotiation_pos_error")})
    row.update(
        {"return": total, "min_distance_episode": closest, "collisions": collisions, "lost": lost,
         "failed": failed, "alive": int(core.alive.sum()), "success": int(lost == failed and components == 1.0),
         "fragmented": int(components > 1.0), "steps": core.steps, "sim_seconds": core.time,
         "settle_time": metrics.settle_time(times, m2, options.settle_tolerance) if np.isfinite(m2).all()
         else math.nan,
         **{name: float(x.mean()) if np.isfinite(x).all() else math.nan
            for name, x in (("m2_mean", m2), ("m1_mean", m1), ("separation_mean", separation))},
         "tracking_error": float(track[-1]),
         "tracking_error_mean": float(track.mean()) if np.isfinite(track).all() else math.nan,
         "wall_s": time.perf_counter() - start})
    row["cost"] = episode_cost(row)
    row.update(idle_cost=math.nan, shepherding_cost=math.nan, score=math.nan)  # the grid's references fill them
    return {name: row[name] for name in ROW_FIELDS}


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """One torch thread while an episode runs, if torch is loaded: a learned policy's per-step batch (n
    drones × 41) is too small to split, and on a busy machine torch's thread pool made episodes ~10× slower."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _video_writer(path: str | os.PathLike | None, fps: float) -> contextlib.AbstractContextManager:
    """A :class:`~herdsim.envs.render.video.VideoWriter` context (None: a context yielding None)."""
    if path is None:
        return contextlib.nullcontext(None)
    from herdsim.envs.render.video import VideoWriter

    return VideoWriter(path, fps=fps)


def _closest(positions: np.ndarray, alive: np.ndarray) -> float:
    """Smallest distance between two of the ``alive`` drones (inf for fewer than two)."""
    live = positions[alive, :2]
    return metrics.min_pairwise_distance(live) if live.shape[0] >= 2 else math.inf


def _sample(core: SingleWorldCore) -> tuple[float, float, float, float, float]:
    """``(time, M2, tracking error, M1, separation penalty)`` of the live drones now (NaN where undefined; the
    separation penalty is the drones' mean of clip((d_safe − d_i)/d_safe, 0, 1), d_i the nearest distance)."""
    view = core.view()
    live = view.positions[view.alive]
    if live.shape[0] < 2:
        return core.time, math.nan, math.nan, math.nan, math.nan
    m2 = metrics.swarm_radius_m2(live)
    nearest = metrics.nearest_neighbour_distances(live)
    d_safe = core.config.rewards.safe_distance
    separation = float(np.clip((d_safe - nearest) / d_safe, 0.0, 1.0).mean())
    error = math.nan
    if view.reference is not None:
        error = float(np.linalg.norm(live.mean(axis=0) - np.asarray(view.reference(view.time).position)))
    return core.time, m2, error, metrics.uniformity_from_distances(nearest).m1, separation
