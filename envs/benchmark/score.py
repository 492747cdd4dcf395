"""The normalised score of an episode: 0 is ``idle`` (no action), 1 the shepherding scheme on the same cell.

Public functions (the bench harness and the learned baselines call these; all pure, floats or arrays):

    terms = cost_terms("aggregate", n=20, alive=20, lost=0, failed=0, m1_mean=0.1, m2_mean=5.4,
                       components=1, separation_mean=0.0, tracking_error_mean=nan)  # name -> value in [0, 1]
    cost = episode_cost(row)                  # row: a ``herdsim bench`` row (any mapping with those fields)
    score = normalised_score(cost, idle_cost, shepherding_cost)

To score a policy object on the harness's own episode loop, with the references computed and cached the
same way: :func:`herdsim.scripts.bench.scoring.score_episode`.

**The cost** C of an episode is a weighted sum of dimensionless terms, each in [0, 1] (0 = perfect), over
the metrics of the episode (swarm units; R = :func:`~herdsim.envs.benchmark.tasks.compact_radius` of the
drones alive at the end at 2 d_safe spacing, 8.5 m for n = 20; d_safe = ``RewardParams.safe_distance`` =
1.5 m, the reward's own scale):

============== ====== ====================================================== ==============================
term           weight value                                                  scale
============== ====== ====================================================== ==============================
compactness    1      min(1, mean_t M2(t) / 2R)                              2R
uniformity     0.5    min(1, mean_t M1(t) / d_safe)                          d_safe
fragmentation  1      1 if the live swarm ends in more than one group        (0 or 1)
separation     1      mean_t mean_i clip((d_safe − d_i(t)) / d_safe, 0, 1)   d_safe (d_i: nearest neighbour)
losses         2      (drones lost other than by scheduled failure) / n      n
tracking       1      min(1, mean_t ‖centroid − p_ref‖ / 2R) (``track``)     2R
============== ====== ====================================================== ==============================

The means over t are over the harness's metric samples (every ``EpisodeOptions.sample_seconds`` = 0.5 s
and at the end, live drones only). So C ∈ [0, 6.5] (``aggregate``: [0, 5.5]). The terms are those the
reward pays per step
(:func:`~herdsim.envs.benchmark.tasks.reward_terms`: cohesion over 2R, uniformity over d_safe, connectivity,
separation, termination), so the reward's optimum — one group packed as tightly as d_safe allows, evenly
spaced, nobody lost, on the reference — is the score's. Like the reward, which is summed over the steps,
compactness, uniformity, separation and tracking are averaged over the episode: a swarm that gathers slowly
scores below one that gathers fast, even if both end in the same shape. Measured (point masses, n = 20,
seeds 0–4, ``herdsim bench``): C_idle 0.94 / 1.94 and C_shepherding 0.36 / 0.36 on ``aggregate`` /
``track``, so the gap is far above the floor below. With fewer than two drones left the swarm metrics are undefined
(NaN), and each term that reads them costs its full weight.

**The score** is ``(C_idle − C) / (C_idle − C_shepherding)``, with both references run on the same task,
scenario, size, seed, backend and robustness values through the same harness code path: ``idle`` scores 0
and shepherding 1 exactly (their own costs give 0/gap and gap/gap); above 1 beats the scheme, below 0 is
worse than standing still (the score is not bounded below: random actions score far below 0). When the
references are closer than :data:`GAP_FLOOR` (the cell barely separates them, or the scheme is worse than
standing still) the denominator is floored at :data:`GAP_FLOOR`: scores stay finite and stay ordered by
cost, shepherding then scores ``gap / GAP_FLOOR`` < 1, which says the cell cannot tell it from idle. Tasks
other than :data:`SCORED_TASKS` have a NaN cost and score.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from herdsim.controllers.base import check_range
from herdsim.envs.benchmark.tasks import RewardParams, compact_radius

SCORED_TASKS = ("aggregate", "track")
"""Tasks that have a normalised score."""

REFERENCE_POLICIES = ("idle", "shepherding")
"""The policies that define score 0 and score 1."""

COST_TERMS = ("compactness", "uniformity", "fragmentation", "separation", "losses", "tracking")
"""Names of the cost terms, in order."""

GAP_FLOOR = 0.05
"""Smallest denominator C_idle − C_shepherding of the score, in cost units (under 1 % of the cost's range)."""

ROW_INPUTS = ("n", "alive", "lost", "failed", "m1_mean", "m2_mean", "components", "separation_mean",
              "tracking_error_mean")
"""The row fields :func:`episode_cost` reads (besides ``task``)."""


@dataclass(frozen=True)
class ScoreParams:
    """Weights and scales of the cost terms (see the module docstring)."""

    compactness: float = 1.0
    """Weight of the episode-mean M2 over twice the compact radius."""
    uniformity: float = 0.5
    """Weight of the episode-mean M1 over d_safe."""
    fragmentation: float = 1.0
    """Weight of ending in more than one connected group."""
    separation: float = 1.0
    """Weight of the episode-mean separation penalty (the reward's, shortfall of d_i below d_safe over d_safe)."""
    losses: float = 2.0
    """Weight of the fraction of the drones lost (crash, collision, leaving the arena)."""
    tracking: float = 1.0
    """Weight of the episode-mean tracking error over twice the compact radius (``track`` only)."""
    safe_distance: float = RewardParams().safe_distance
    """d_safe, swarm units: the scale of uniformity and separation, and half the spacing of R."""

    def __post_init__(self) -> None:
        for f in fields(self):
            check_range("ScoreParams", f.name, getattr(self, f.name), 0.0, low_open=f.name == "safe_distance")


def cost_terms(
    task: str, *, n: Any, alive: Any, lost: Any, failed: Any, m1_mean: Any, m2_mean: Any, components: Any,
    separation_mean: Any, tracking_error_mean: Any, params: ScoreParams | None = None,
) -> dict[str, np.ndarray]:
    """The unweighted cost terms of episodes, each in [0, 1] (0: perfect).

    Args:
        task: the task (``track`` adds the tracking term; tasks outside :data:`SCORED_TASKS` give NaN).
        n: drones at the start; ``alive``: at the end; ``lost``: lost to any cause; ``failed``: lost to
            their scheduled failure (counts, scalars or ``(k,)`` arrays alike).
        m1_mean, m2_mean: means of M1 and M2 over the episode, m; ``components``: final component count;
            ``separation_mean``: mean separation penalty in [0, 1]; ``tracking_error_mean``: mean
            ‖centroid − p_ref‖, m (ignored unless ``track``). NaN metrics (fewer than two drones left) cost
            the full term.
        params: weights and scales (default :class:`ScoreParams`).

    Returns:
        :data:`COST_TERMS` → float64 arrays of the broadcast shape.
    """
    if task not in SCORED_TASKS:
        nan = np.full(np.shape(n), math.nan)
        return {name: nan for name in COST_TERMS}
    params = params or ScoreParams()
    d_safe = params.safe_distance
    x = {name: np.asarray(value, dtype=float) for name, value in (
        ("n", n), ("alive", alive), ("lost", lost), ("failed", failed), ("m1", m1_mean), ("m2", m2_mean),
        ("components", components), ("separation", separation_mean), ("track", tracking_error_mean))}
    radius = compact_radius(x["alive"], 2.0 * d_safe)
    terms = {
        "compactness": _bounded(x["m2"] / (2.0 * radius)),
        "uniformity": _bounded(x["m1"] / d_safe),
        "fragmentation": np.where(x["components"] == 1.0, 0.0, 1.0),  # NaN (< 2 drones left): 1
        "separation": _bounded(x["separation"]),
        "losses": np.clip((x["lost"] - x["failed"]) / x["n"], 0.0, 1.0),
        "tracking": _bounded(x["track"] / (2.0 * radius)) if task == "track" else np.zeros(np.shape(radius)),
    }
    shape = np.broadcast_shapes(*(np.shape(value) for value in terms.values()))
    return {name: np.broadcast_to(value, shape).astype(float) for name, value in terms.items()}


def _bounded(ratio: np.ndarray) -> np.ndarray:
    """``min(1, ratio)`` for a non-negative ratio, 1 where it is NaN (undefined: the full cost)."""
    return np.where(np.isnan(ratio), 1.0, np.minimum(ratio, 1.0))


def weighted_cost(terms: Mapping[str, np.ndarray], params: ScoreParams | None = None) -> np.ndarray:
    """C = Σ weight · term over :data:`COST_TERMS` (arrays of the terms' shape)."""
    params = params or ScoreParams()
    return sum(getattr(params, name) * np.asarray(terms[name], dtype=float) for name in COST_TERMS)


def episode_cost(row: Mapping[str, Any], params: ScoreParams | None = None) -> float:
    """The cost C of one episode from its bench row (fields ``task`` and :data:`ROW_INPUTS`); NaN for tasks
    without a score. An episode whose swarm fell below two drones has NaN episode means (``m2_mean``, ...):
    those terms cost their full weight, as a swarm that is gone is the worst outcome, not a missing one."""
    if row["task"] not in SCORED_TASKS:
        return math.nan
    terms = cost_terms(row["task"], **{name: row[name] for name in ROW_INPUTS}, params=params)
    return float(weighted_cost(terms, params))


def normalised_score(cost: Any, idle_cost: Any, shepherding_cost: Any, floor: float = GAP_FLOOR) -> Any:
    """``(C_idle − C) / max(C_idle − C_shepherding, floor)``: 0 at idle's cost, 1 at the scheme's.

    Args:
        cost: the episode's cost C (a float or an array).
        idle_cost: C of ``idle`` on the same cell.
        shepherding_cost: C of the shepherding scheme on the same cell.
        floor: smallest denominator (see the module docstring), cost units.

    Returns:
        The score (a float for float inputs; NaN where an input is NaN).
    """
    gap = np.maximum(np.asarray(idle_cost, dtype=float) - np.asarray(shepherding_cost, dtype=float), floor)
    score = (np.asarray(idle_cost, dtype=float) - np.asarray(cost, dtype=float)) / gap
    return float(score) if np.ndim(score) == 0 else score
