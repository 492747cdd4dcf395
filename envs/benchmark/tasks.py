"""The benchmark's tasks: reset distribution, altitude schedule, reward terms and terminations.

A task only reads arrays (positions, velocities, graphs) and never steps a simulator (STYLE §1); the
env core (:mod:`herdsim.envs.swarm_env`) owns the backend. All lengths are swarm units (paper metres;
the world is ``scale`` times larger), horizontal vectors are ``(n, 2)``.

    task = TASKS["aggregate"]()
    episode = task.episode(rng, n=10, scenario=None, r_s=8.4, altitude=20.0, ground=0.0)
    terms = reward_terms(context, RewardParams(), r_s=8.4)  # (len(REWARD_TERMS), n) weighted terms; sum = reward

Reward terms: eight penalties, each a weight times a value in [-1, 0], the termination penalty and an
``alive`` bonus, so a step's reward lies in [-Σ penalty weights, alive]. Every term is a dimensionless ratio
with its scale written beside it; R = :func:`compact_radius` of the live drones at 2 d_safe spacing (8.5 m
for n = 20 at d_safe = 1.5 m):

- ``cohesion``: −min(1, ‖p_i − c‖/(2R)), c the task's target centre (aggregate: the centroid of the live
  drones, or the initial centroid with ``AggregateTask(anchored=True)``; track and mission: the reference
  p_t(t)). Linear from the centre out, no dead zone: it keeps
  pulling until the swarm is packed as tightly as ``separation`` allows (scale 2R: a drone two compact
  radii out pays the full weight).
- ``separation``: −clip((d_safe − d_i)/d_safe, 0, 1), d_i the nearest-neighbour distance (scale d_safe).
- ``uniformity``: −min(1, |d_i − d̄|/d_safe), d̄ the mean nearest-neighbour distance of the live drones: its
  team mean is the uniformity metric M1 over d_safe, the same ratio as the normalised score's uniformity
  term (:mod:`herdsim.envs.benchmark.score`).
- ``alignment``: −min(1, ‖v_i − v_c‖/speed_scale), v_c the target velocity (0 when aggregating).
- ``drift``: −min(1, ‖v̄ − v_c‖/speed_scale), v̄ the mean velocity of the live drones (a team term, the same
  for every drone of a world). On ``aggregate`` the target centre is the group's own centroid, so without it
  nothing held the group in place: PPO actors that flew the whole swarm out of the arena together, at
  13–33 m/s, paid at most ``alignment``'s 0.05 per drone-step, and the arena's edge was 10–25 s away, far
  beyond γ = 0.99's 2 s horizon. Drones converging on each other leave v̄ unchanged, so it does not tax
  aggregating. Its weight is 0 by default (``herdsim train --drift-weight`` sets it): at 0.5, with or without
  an alive bonus of 4.6, PPO's training swarms still lost nearly every drone (README, stop 21), and so they did
  with the anchored target (``herdsim train --anchored-target``, stop 22).
- ``effort``: −min(1, ‖a_i‖²/a_max²), a_i the realised horizontal acceleration over the step.
- ``connectivity``: |component of i|/n_live − 1 (0 while the swarm is one connected group).
- ``altitude``: −min(1, |z_i − z_ref,i|/altitude_tolerance) (always 0 on the point-mass backend).
- ``termination``: −1 on the step a drone terminates (crash, collision or leaving the arena).
- ``alive``: +1 on every step a drone acts and does not terminate (Gymnasium's ``healthy_reward``). The
  penalties are ≤ 0, so without it a drone that leaves early stops paying them: at γ = 0.99 colliding at once
  (−10) was worth more than living on (−25 for the shepherding scheme, −60 standing still). At +1 a policy
  whose mean step reward is below −0.1 (random drones: −0.48) still gains by leaving (at γ = 0.99 living on is
  worth about 100 steps of it, leaving −10); an alive weight at the penalty weights' sum (4.1) makes every live
  step's reward ≥ 0, so leaving never pays (``herdsim train --alive-bonus`` sets it for training; the score,
  computed from the metrics, does not change).

The optimum of the sum is the score's optimum: one connected group packed as tightly as d_safe allows
around the target centre, at even spacing, at rest (or at the reference velocity), with no drone lost; and
getting there pays within the discount horizon. With ``alignment`` at 0.5 it did not: moving 1 m at any speed
cost 12.5 (0.25 per step at 1 m/s), more than the ≈ 6 that being 1 m nearer the centre earns within
γ = 0.99's 100-step horizon, so the shepherding scheme's discounted return from the start (−64.8) was below
standing still (−59.7) and PPO learned to stand still. At 0.05 (as ``effort``) the scheme's is −44.6.
Measured as ``return / steps`` of ``herdsim bench --policies idle random shepherding --sizes 20 --seeds 0-4``
(point masses, 30 s ``aggregate`` episodes; the mean per-step team reward, ``alive`` included): idle
+0.40, random −0.48, shepherding +0.75 (with ``drift`` at 0.5: +0.40, −0.54, +0.74). With ``alignment`` 0.5
and no ``alive`` term the same runs gave
−0.60, −1.54 and −0.29 (and, before cohesion pulled all the way in, −0.16, −1.21 and −0.07).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import Reference, ReferenceSample, check_choice, check_range, sample_reference
from herdsim.controllers.graph import NeighbourGraph
from herdsim.controllers.graph_kernels import (
    climb_references_into,
    live_centroids_into,
    reward_terms_into,
    termination_flags,
)
from herdsim.controllers.negotiation import reference_samples
from herdsim.envs.benchmark.scenarios import (
    INFORMED_FRACTION,
    SCENARIOS,
    Delayed,
    StraightThenCircle,
    ToTarget,
    informed_mask,
    reference_table,
    sample_reference_table,
)

REWARD_TERMS = (
    "cohesion", "separation", "uniformity", "alignment", "drift", "effort", "connectivity", "altitude",
    "termination", "alive",
)
"""Names of the reward terms, in the order they are reported."""

TERMINATION_CAUSES = ("crash", "collision", "out_of_arena", "failure")
"""Why a drone can terminate (reported in ``infos[agent]["termination_cause"]``); ``"failure"``: its failure
time (``SwarmEnvConfig.failures``) has come, the motors are out."""


@dataclass(frozen=True)
class RewardParams:
    """Weights and scales of the reward terms (see the module docstring for the formulas)."""

    cohesion: float = 1.0
    """Weight of the distance to the target centre, in units of twice the compact radius."""
    separation: float = 1.0
    """Weight of keeping the nearest neighbour beyond ``safe_distance``."""
    uniformity: float = 0.5
    """Weight of the nearest-neighbour distance's deviation from the swarm mean, in units of d_safe."""
    alignment: float = 0.05
    """Weight of matching the target velocity (small: moving towards the group must pay within the discount
    horizon; the tracking error is the cohesion term's)."""
    drift: float = 0.0
    """Weight of the live drones' mean velocity against the target velocity (team term: it holds the group
    in place while aggregating, and costs nothing for drones moving towards each other). Off by default: at 0.5
    it did not keep PPO's training swarms together (README), and the score does not charge a wandering swarm."""
    effort: float = 0.05
    """Weight of the realised horizontal acceleration."""
    connectivity: float = 1.0
    """Weight of belonging to the largest possible connected group (team term)."""
    altitude: float = 0.5
    """Weight of holding the altitude reference."""
    termination: float = 10.0
    """Penalty on the step a drone terminates."""
    alive: float = 1.0
    """Bonus on every step a drone acts and does not terminate (living must be worth more than leaving)."""
    safe_distance: float = 1.5
    """d_safe in swarm units: nearer neighbours are penalised (r_b of the paper)."""
    speed_scale: float = 2.0
    """Velocity error, m/s, at which the alignment and drift terms saturate (the paper's reference speed)."""
    altitude_tolerance: float = 2.0
    """Altitude error, m, at which the altitude term saturates."""

    def __post_init__(self) -> None:
        for name in REWARD_TERMS:
            check_range("RewardParams", name, getattr(self, name), 0.0)
        for name in ("safe_distance", "speed_scale", "altitude_tolerance"):
            check_range("RewardParams", name, getattr(self, name), 0.0, low_open=True)

    @functools.cached_property
    def weights(self) -> np.ndarray:
        """``(len(REWARD_TERMS),)`` the term weights in :data:`REWARD_TERMS` order."""
        return np.array([getattr(self, name) for name in REWARD_TERMS])


@dataclass(frozen=True)
class TerminationParams:
    """When a drone leaves the episode (PettingZoo removes it from ``agents`` and it never returns)."""

    collision_distance: float = 0.5
    """Two live drones nearer than this in 3-D (swarm units) both terminate (collision)."""
    arena_radius: float = 200.0
    """A drone farther than this from the origin (horizontally, swarm units) terminates."""
    ceiling: float = 100.0
    """A drone above this altitude (swarm units) terminates (out of the arena)."""
    enabled: bool = True
    """False: no drone terminates by a crash, a collision or leaving the arena, and episodes end only by
    time (the paper's numerical study, ``herdsim repro``, where collisions and spread are metrics, not
    episode ends); scheduled failures (``SwarmEnvConfig.failures``) still apply."""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise ValueError(f"TerminationParams.enabled = {self.enabled!r} is invalid: it must be True or False")
        check_range("TerminationParams", "collision_distance", self.collision_distance, 0.0)
        check_range("TerminationParams", "arena_radius", self.arena_radius, 0.0, low_open=True)
        check_range("TerminationParams", "ceiling", self.ceiling, 0.0, low_open=True)


@dataclass(frozen=True, eq=False)
class Episode:
    """What a reset draws: the start and the information the swarm is given.

    Attributes:
        positions: ``(n, 3)`` start positions, swarm units (z: start altitude).
        informed: ``(n,)`` bool, drones that know ``reference``.
        reference: the virtual-centre target ``t -> (p_t, v_t, a_t)`` with ``(2,)`` fields, or None.
        centroid: ``(2,)`` initial centroid (the aggregation target of free swarming).
        takeoff_time: ``(n,)`` seconds at which each drone starts climbing (all 0 when already airborne).
    """

    positions: np.ndarray
    informed: np.ndarray
    reference: Reference | None
    centroid: np.ndarray
    takeoff_time: np.ndarray


class WorldReferences:
    """The references of a batch of worlds, one per world, sampled together.

    ``refs(t)`` with ``(n_worlds,)`` times gives each world's sample as ``(n_worlds, d)`` arrays; with
    ``(T, n_worlds * n)`` per-robot times (the negotiation's sub-steps, robots in world-major order) it
    gives ``(T, n_worlds * n, d)`` arrays, every robot its own world's reference (one world: ``(T, 1, d)``, which
    broadcasts over its robots).

    Args:
        references: one reference per world (``vectorized``: each takes a ``(T,)`` array of times).
        n: robots per world.
    """

    vectorized = True

    def __init__(self, references: list[Reference], n: int) -> None:
        self.references = list(references)
        self.n = n
        self.table = reference_table(self.references)
        """``(n_worlds, REFERENCE_ROW)`` the references' compiled rows (one kernel call samples them all), or
        None where a world's reference has none (a user's: sampled by calling it)."""

    def __call__(self, t: float | np.ndarray) -> ReferenceSample:
        t = np.asarray(t, dtype=float)
        if self.table is not None:
            return self._compiled(t)
        if t.ndim == 1 and len(self.references) == 1:  # one world: its reference at (1,) times, (1, d) arrays
            return ReferenceSample(*sample_reference(self.references[0], t))
        if t.ndim == 1:
            samples = [ref(float(tw)) for ref, tw in zip(self.references, t, strict=True)]
            return ReferenceSample(*(np.stack([np.asarray(getattr(x, f), dtype=float) for x in samples])
                                     for f in ("position", "velocity", "acceleration")))
        if len(self.references) == 1:  # one world: (T, 1, d), broadcast over its robots (the same values)
            return ReferenceSample(*(x[:, None, :] for x in sample_reference(self.references[0], t[:, 0])))
        per_world = [sample_reference(ref, t[:, w * self.n]) for w, ref in enumerate(self.references)]
        return ReferenceSample(*(np.repeat(np.stack([x[f] for x in per_world], axis=1), self.n, axis=1)
                                 for f in range(3)))

    def substep_samples(self, t: np.ndarray, dt: float, substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``reference_samples(self, np.repeat(t, n), dt, substeps)`` for ``(n_worlds,)`` episode times ``t``:
        each world's reference at its ``substeps`` negotiation sub-steps, ``(substeps, 1, d)`` for one world,
        ``(substeps, n_worlds n, d)`` otherwise (without the per-robot clocks where :attr:`table` is set)."""
        if self.table is None:
            return reference_samples(self, np.repeat(t, self.n), dt, substeps)
        return self._per_robot(sample_reference_table(self.table, substep_offsets(dt, substeps) + t[None, :]))

    def _compiled(self, t: np.ndarray) -> ReferenceSample:
        """:meth:`__call__` through :attr:`table`: the same shapes, one kernel call."""
        if t.ndim == 1:
            return ReferenceSample(*(x[0] for x in sample_reference_table(self.table, t[None, :])))
        # (T, n_worlds, d) at each world's first robot's clock
        return ReferenceSample(*self._per_robot(sample_reference_table(self.table, t[:, ::self.n])))

    def _per_robot(self, samples: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """``(T, n_worlds, d)`` samples as ``(T, 1, d)`` for one world (broadcast over its robots), else
        ``(T, n_worlds n, d)``: every robot its own world's."""
        if len(self.references) == 1:
            return samples
        return tuple(np.repeat(x, self.n, axis=1) for x in samples)


@functools.lru_cache(maxsize=16)
def substep_offsets(dt: float, substeps: int) -> np.ndarray:
    """``(substeps, 1)`` read-only times of a control step's negotiation sub-steps from its start, s (the same
    every step: kept)."""
    offsets = ((dt / substeps) * np.arange(substeps))[:, None]
    offsets.setflags(write=False)
    return offsets


@dataclass(frozen=True, eq=False)
class Episodes:
    """The episodes of a batch of worlds, stacked (each field of :class:`Episode` with a world axis first).

    Attributes:
        positions: ``(n_worlds, n, 3)``.
        informed: ``(n_worlds, n)`` bool.
        reference: :class:`WorldReferences`, or None for tasks without a reference.
        centroid: ``(n_worlds, 2)``.
        takeoff_time: ``(n_worlds, n)``.
        worlds: the per-world :class:`Episode` objects.
    """

    positions: np.ndarray
    informed: np.ndarray
    reference: WorldReferences | None
    centroid: np.ndarray
    takeoff_time: np.ndarray
    worlds: list[Episode]

    @classmethod
    def stack(cls, episodes: list[Episode]) -> Episodes:
        n = episodes[0].positions.shape[0]
        refs = [e.reference for e in episodes]
        reference = None if refs[0] is None else WorldReferences(refs, n)
        return cls(np.stack([e.positions for e in episodes]), np.stack([e.informed for e in episodes]), reference,
                   np.stack([e.centroid for e in episodes]), np.stack([e.takeoff_time for e in episodes]),
                   list(episodes))

    def replaced(self, worlds: np.ndarray, episodes: list[Episode]) -> Episodes:
        """These episodes with those of ``worlds`` ((k,) int) replaced by ``episodes`` (k of them): copies of
        the stacked arrays with those rows written (what :meth:`stack` of the merged list gives, without
        restacking every world)."""
        merged = list(self.worlds)
        arrays = [a.copy() for a in (self.positions, self.informed, self.centroid, self.takeoff_time)]
        for w, episode in zip(np.asarray(worlds).tolist(), episodes, strict=True):
            merged[w] = episode
            for array, row in zip(arrays, (episode.positions, episode.informed, episode.centroid,
                                           episode.takeoff_time), strict=True):
                array[w] = row
        positions, informed, centroid, takeoff_time = arrays
        n = positions.shape[1]
        reference = None if self.reference is None else WorldReferences([e.reference for e in merged], n)
        return Episodes(positions, informed, reference, centroid, takeoff_time, merged)


@dataclass(frozen=True, eq=False)
class StepContext:
    """Everything a task needs to score one control step (arrays over all n drones).

    Attributes:
        positions: ``(n, 2)`` horizontal positions after the step.
        velocities: ``(n, 2)`` horizontal velocities after the step.
        acceleration: ``(n, 2)`` realised horizontal acceleration over the step.
        altitude_error: ``(n,)`` z − z_ref.
        graph: metric graph within r_s over the drones still alive.
        los: its line-of-sight subset.
        acted: ``(n,)`` bool, drones that were alive at the start of the step (the ones scored).
        alive: ``(n,)`` bool, drones alive after the step's terminations.
        terminated: ``(n,)`` bool, drones that terminated in this step by their own doing (the termination
            penalty; scheduled failures are left out).
        target: the target centre sample (position, velocity) at the step's end time.
        max_acceleration: a_max of the effort term, m/s².
    """

    positions: np.ndarray
    velocities: np.ndarray
    acceleration: np.ndarray
    altitude_error: np.ndarray
    graph: NeighbourGraph
    los: NeighbourGraph
    acted: np.ndarray
    alive: np.ndarray
    terminated: np.ndarray
    target: tuple[np.ndarray, np.ndarray]
    max_acceleration: float


def compact_radius(n: int | np.ndarray, spacing: float) -> float | np.ndarray:
    """Radius of a hexagonally packed disc of ``n`` drones at ``spacing`` (plus half a spacing).

    The reward kernel (``graph_kernels.reward_terms_into``) computes the same expression per world; the
    reward oracle test holds the two together."""
    return spacing * np.sqrt(np.maximum(n, 1) * math.sqrt(3.0) / (2.0 * math.pi)) + 0.5 * spacing


def _rows(x: object, dtype: type, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` as an array of ``dtype`` and ``shape``: itself (any strides) where it already is one."""
    a = x if type(x) is np.ndarray and x.dtype == dtype else np.asarray(x, dtype=dtype)
    return a if a.shape == shape else a.reshape(shape)


def reward_terms(ctx: StepContext, params: RewardParams, r_s: float) -> np.ndarray:
    """The weighted reward terms of every drone (zero for drones that did not act this step).

    Every swarm-level quantity (the live count, the target centre, the mean spacing, the components) is
    taken per world: the arrays of ``ctx`` may carry leading world axes, ``(..., n)``.

    Args:
        ctx: the step's arrays.
        params: weights and scales.
        r_s: sensing range, swarm units.

    Returns:
        ``(len(REWARD_TERMS), ..., n)`` float64, one row per term in :data:`REWARD_TERMS` order; the sums
        over the first axis are the rewards.
    """
    alive = np.asarray(ctx.alive)
    shape = alive.shape
    n = shape[-1]
    worlds = alive.size // n
    planar, flat = (worlds, n, 2), (worlds, n)
    out = np.empty((len(REWARD_TERMS), worlds, n))
    reward_terms_into(_rows(ctx.positions, np.float64, planar), _rows(ctx.velocities, np.float64, planar),
                      _rows(ctx.acceleration, np.float64, planar), _rows(ctx.altitude_error, np.float64, flat),
                      _rows(alive, np.bool_, flat), _rows(ctx.acted, np.bool_, flat),
                      _rows(ctx.terminated, np.bool_, flat), _rows(ctx.target[0], np.float64, (worlds, 2)),
                      _rows(ctx.target[1], np.float64, (worlds, 2)), ctx.los.i, _rows(ctx.los.distance, np.float64,
                      ctx.los.distance.shape), ctx.graph.i, ctx.graph.j, params.weights, float(params.safe_distance),
                      float(params.speed_scale), float(params.altitude_tolerance), float(ctx.max_acceleration),
                      float(r_s), out)
    return out if len(shape) == 2 else out.reshape(len(REWARD_TERMS), *shape)


def terminations(
    positions: np.ndarray, altitude: np.ndarray, crashed: np.ndarray, alive: np.ndarray,
    graph: NeighbourGraph, params: TerminationParams, failed: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Which live drones terminate now, by cause.

    Args:
        positions: ``(n, 2)`` horizontal positions, swarm units.
        altitude: ``(n,)`` z, swarm units.
        crashed: ``(n,)`` bool crash flags from the backend (ground contact, flipped, non-finite state).
        alive: ``(n,)`` bool, drones alive before this step's terminations.
        graph: metric graph over the live drones (its edges give the nearest pairs; drones terminated
            earlier are not in it, so a crashed or failed drone never collides with the live swarm).
        params: thresholds.
        failed: ``(n,)`` bool, drones whose failure time has come (None: none).

    Returns:
        :data:`TERMINATION_CAUSES` → ``(n,)`` bool (only live drones can be True). A failing drone has the
        cause ``"failure"`` only (a drone it collides with still terminates by ``"collision"``). With
        ``params.enabled`` False only failures terminate.
    """
    n = graph.n
    crash, collision, outside, failure = (np.empty(n, dtype=bool) for _ in range(4))
    rows = np.ascontiguousarray
    termination_flags(graph.i, graph.j, rows(graph.distance), rows(positions, dtype=float), rows(altitude, dtype=float),
                      rows(crashed, dtype=bool), rows(alive, dtype=bool),
                      np.zeros(0, dtype=bool) if failed is None else rows(failed, dtype=bool),
                      bool(params.enabled), *termination_limits(params), crash, collision, outside, failure)
    return {"crash": crash, "collision": collision, "out_of_arena": outside, "failure": failure}


def termination_limits(params: TerminationParams) -> tuple[float, float, float, float]:
    """``(d_c, d_c², R², ceiling)`` of :func:`~herdsim.controllers.graph_kernels.termination_flags`."""
    return (float(params.collision_distance), float(params.collision_distance) ** 2, float(params.arena_radius) ** 2,
            float(params.ceiling))


@dataclass(frozen=True)
class Task:
    """Base task: free aggregation at a fixed altitude (subclasses change the episode and the target).

    ``ground`` below is the resting height of a landed drone on backends that start on the ground for a
    take-off, or None where drones start airborne (the point-mass backend).
    """

    name = "aggregate"
    description = "aggregate into one integrated, uniform, stable swarm (free swarming, eq. 3)"
    default_scenario = "case1"

    def default_seconds(self, n: int, backend: str, altitude: float) -> float:
        """Episode length in seconds when the config leaves it open."""
        return 30.0

    def episode(
        self, rng: np.random.Generator, *, n: int, scenario: str | None, r_s: float, altitude: float,
        ground: float | None, layout: np.ndarray | None = None,
    ) -> Episode:
        """Draw an episode start: a registered scenario's horizontal layout, at cruise altitude.

        ``layout``: ``(n, 2)`` horizontal start positions to use instead of drawing the scenario's (nothing
        is drawn for the layout then; ``SwarmEnvConfig.positions``)."""
        xy = self._layout(rng, n, scenario, r_s, layout)
        return Episode(self._lift(xy, altitude), np.zeros(n, bool), None, xy.mean(axis=0), np.zeros(n))

    def target(self, t: float, episode: Episode, positions: np.ndarray, alive: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Target centre ``((..., 2) position, (..., 2) velocity)``: here the live drones' centroid, at rest.

        ``t`` is a time, or ``(n_worlds,)`` times with :class:`Episodes`, ``(n_worlds, n, 2)`` positions and
        ``(n_worlds, n)`` alive flags.
        """
        worlds = (1, *alive.shape) if alive.ndim == 1 else alive.shape
        centre = np.empty((worlds[0], 2))
        live_centroids_into(positions.reshape(*worlds, 2), alive.reshape(worlds),
                            np.asarray(episode.centroid, dtype=float).reshape(-1, 2), centre)
        centre = centre.reshape(np.shape(episode.centroid))
        return centre, np.zeros_like(centre)

    def altitude_reference(self, t: float, episode: Episode, altitude: float) -> np.ndarray:
        """``(..., n)`` z_ref at time ``t`` (``(n_worlds,)`` times with :class:`Episodes`): the cruise altitude."""
        return np.full(episode.positions.shape[:-1], altitude)

    def horizontal_gate(self, z: np.ndarray, altitude: float, ground: float | None,
                        t: np.ndarray | None = None) -> np.ndarray:
        """``(..., n)`` bool: drones whose horizontal command is applied (all, unless taking off); ``t``:
        ``(...,)`` episode times (the mission's ``gate='climbed'`` reads them)."""
        return np.ones(z.shape, dtype=bool)

    def _layout(self, rng: np.random.Generator, n: int, scenario: str | None, r_s: float,
                layout: np.ndarray | None = None) -> np.ndarray:
        if layout is not None:
            xy = np.array(np.asarray(layout, dtype=float)[:, :2])
            if xy.shape != (n, 2):
                raise ValueError(f"the start layout has {xy.shape[0]} positions for n = {n} drones")
            return xy
        name = scenario or self.default_scenario
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}: choose one of {', '.join(map(repr, SCENARIOS))}")
        return np.array(SCENARIOS[name](rng, n=n, r_s=r_s).positions[:, :2], dtype=float)

    @staticmethod
    def _lift(xy: np.ndarray, z: float) -> np.ndarray:
        return np.column_stack([xy, np.full(xy.shape[0], z)])


@dataclass(frozen=True)
class AggregateTask(Task):
    """Aggregate into one integrated, uniform, stable swarm around the initial centroid (eq. 3)."""

    anchored: bool = False
    """Hold the target centre at the initial centroid, at rest, instead of following the live drones' centroid,
    so that ``cohesion`` charges a swarm that wanders off as a group (a training option; the score reads only
    the metrics). The drones see it: without a reference the negotiated centre p̂ (observation ``[4:6]``) stays
    at the initial centroid."""

    def target(self, t: float, episode: Episode, positions: np.ndarray, alive: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        if not self.anchored:
            return super().target(t, episode, positions, alive)
        centre = np.asarray(episode.centroid, dtype=float)
        return centre, np.zeros_like(centre)


@dataclass(frozen=True)
class TrackTask(Task):
    """Follow a moving reference known to 1/5 of the drones (eqs. 8a/8b; the paper's Fig. 4)."""

    name = "track"
    description = "follow a moving reference (straight, then a circle) with 1/5 informed drones"
    default_scenario = "track"
    speed: float = 2.0
    """Reference speed, m/s."""
    straight_time: float = 30.0
    """Straight segment along +x before the circle, s."""
    radius: float = 40.0
    """Circle radius, swarm units."""
    informed_fraction: float = INFORMED_FRACTION
    """Fraction of the drones that know the reference, in (0, 1]: ``max(1, round(fraction · n))`` random ones."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_range(owner, "speed", self.speed, 0.0, low_open=True)
        check_range(owner, "straight_time", self.straight_time, 0.0)
        check_range(owner, "radius", self.radius, 0.0, low_open=True)
        check_range(owner, "informed_fraction", self.informed_fraction, 0.0, 1.0, low_open=True)

    def _informed(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return informed_mask(max(1, round(self.informed_fraction * n)), n, has_reference=True, rng=rng)

    def default_seconds(self, n: int, backend: str, altitude: float) -> float:
        return 60.0

    def episode(
        self, rng: np.random.Generator, *, n: int, scenario: str | None, r_s: float, altitude: float,
        ground: float | None, layout: np.ndarray | None = None,
    ) -> Episode:
        xy = self._layout(rng, n, scenario, r_s, layout)
        centroid = xy.mean(axis=0)
        reference = StraightThenCircle(centroid, self.speed, self.straight_time, self.radius)
        informed = self._informed(n, rng)
        return Episode(self._lift(xy, altitude), informed, reference, centroid, np.zeros(n))

    def target(self, t: float, episode: Episode, positions: np.ndarray, alive: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        sample = episode.reference(t)
        return np.asarray(sample.position, dtype=float), np.asarray(sample.velocity, dtype=float)


@dataclass(frozen=True)
class MissionTask(TrackTask):
    """The full flight of the paper's §5.3: take-off and climb in batches (MuJoCo), aggregate, then fly
    to a target at 2 m/s. On the point-mass backend the drones start airborne (no take-off phase).

    Until a drone has climbed to ``gate_fraction`` of the cruise altitude the env ignores its horizontal
    command: the task flies the take-off, not the policy. With ``gate='climbed'`` (``herdsim fly``) every
    horizontal command waits until the last batch has reached altitude and ``settle_seconds`` have passed
    (:meth:`law_start`).

    Timeline (MuJoCo; on point masses the climb takes 0 s): take-off batches every ``batch_interval`` s
    climbing at ``climb_rate`` (:meth:`climb_seconds`), ``settle_seconds`` of hover, ``aggregate_seconds``
    with the reference held at the initial centroid, then the reference moves to ``target_offset`` at
    ``speed`` (:meth:`track_start`).
    """

    name = "mission"
    description = "take-off and climb (MuJoCo), aggregate, then fly to a target at 2 m/s"
    default_scenario = "case1"
    aggregate_seconds: float = 20.0
    """Hold the reference at the initial centroid this long after the last drone reached altitude."""
    target_offset: tuple[float, float] = (60.0, 0.0)
    """Target relative to the initial centroid, swarm units."""
    batch_size: int = 10
    """Drones that take off together (MuJoCo)."""
    batch_interval: float = 1.5
    """Seconds between two take-off batches (MuJoCo)."""
    climb_rate: float = 3.0
    """Climb speed of the altitude reference, m/s (MuJoCo)."""
    gate_fraction: float = 0.5
    """Horizontal commands act once z ≥ ground + gate_fraction·(altitude − ground) (``gate='altitude'``)."""
    settle_seconds: float = 0.0
    """Hover after the last batch reached altitude, before the aggregation time starts, s."""
    gate: str = "altitude"
    """When horizontal commands act: 'altitude' (per drone, above ``gate_fraction``) or 'climbed' (every
    drone from :meth:`law_start` on; before, the drones hold their take-off spots)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("MissionTask", "settle_seconds", self.settle_seconds, 0.0)
        check_choice("MissionTask", "gate", self.gate, ("altitude", "climbed"))
        check_range("MissionTask", "aggregate_seconds", self.aggregate_seconds, 0.0)
        check_range("MissionTask", "batch_size", self.batch_size, 1)
        check_range("MissionTask", "batch_interval", self.batch_interval, 0.0)
        check_range("MissionTask", "climb_rate", self.climb_rate, 0.0, low_open=True)
        check_range("MissionTask", "gate_fraction", self.gate_fraction, 0.0, 1.0)

    def climb_seconds(self, n: int, altitude: float, ground: float | None) -> float:
        """Time until the last take-off batch reaches cruise altitude (0 when starting airborne)."""
        if ground is None:
            return 0.0
        batches = math.ceil(n / self.batch_size)
        return (batches - 1) * self.batch_interval + max(altitude - ground, 0.0) / self.climb_rate

    def law_start(self, n: int, altitude: float, ground: float | None) -> float:
        """When every drone has climbed and settled, s (0 when starting airborne)."""
        return 0.0 if ground is None else self.climb_seconds(n, altitude, ground) + self.settle_seconds

    def track_start(self, n: int, altitude: float, ground: float | None) -> float:
        """When the reference starts to move, s."""
        return self.law_start(n, altitude, ground) + self.aggregate_seconds

    def default_seconds(self, n: int, backend: str, altitude: float) -> float:
        climb = self.law_start(n, altitude, 0.0) if backend == "mujoco" else 0.0
        travel = math.hypot(*self.target_offset) / self.speed
        return climb + self.aggregate_seconds + travel + 10.0

    def episode(
        self, rng: np.random.Generator, *, n: int, scenario: str | None, r_s: float, altitude: float,
        ground: float | None, layout: np.ndarray | None = None,
    ) -> Episode:
        xy = self._layout(rng, n, scenario, r_s, layout)
        centroid = xy.mean(axis=0)
        start_z = altitude if ground is None else ground
        takeoff = np.zeros(n) if ground is None else (np.arange(n) // self.batch_size) * self.batch_interval
        delay = self.track_start(n, altitude, ground)
        reference = Delayed(ToTarget(centroid, centroid + np.asarray(self.target_offset), self.speed), delay)
        informed = self._informed(n, rng)
        return Episode(self._lift(xy, start_z), informed, reference, centroid, takeoff)

    def altitude_reference(self, t: float, episode: Episode, altitude: float) -> np.ndarray:
        start, takeoff = episode.positions[..., 2], episode.takeoff_time
        out = np.empty(start.shape)
        climb_references_into(np.asarray(t, dtype=float).reshape(-1), start.reshape(-1, start.shape[-1]),
                              takeoff.reshape(-1, takeoff.shape[-1]), float(self.climb_rate), float(altitude),
                              out.reshape(-1, out.shape[-1]))
        return out

    def horizontal_gate(self, z: np.ndarray, altitude: float, ground: float | None,
                        t: np.ndarray | None = None) -> np.ndarray:
        if ground is None:
            return np.ones(z.shape, dtype=bool)
        if self.gate == "climbed":
            if t is None:
                raise ValueError("MissionTask(gate='climbed') needs the episode times t")
            start = self.law_start(z.shape[-1], altitude, ground)
            ready = np.asarray(t, dtype=float)[..., None] >= start - 1e-9
            return ready | np.zeros(z.shape, dtype=bool)  # broadcast over the drones (np.broadcast_to costs 3×)
        return z >= ground + self.gate_fraction * (altitude - ground)


TASKS: dict[str, type[Task]] = {"aggregate": AggregateTask, "track": TrackTask, "mission": MissionTask}
"""Registered tasks: name → class (instantiate with defaults or overrides)."""
