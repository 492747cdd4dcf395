"""The batched core shared by the PettingZoo and Gymnasium environments, and its one configuration object.

``SwarmCore`` works on arrays only: ``(n, act_dim)`` actions in; ``(n, obs_dim)`` observations, ``(n,)``
rewards and named reward terms out. Each step it advances the backend by one control period, detects
terminations, rebuilds the metric graph over the live drones, runs one negotiation step as every drone's
onboard communication layer (:class:`~herdsim.controllers.negotiation.Negotiator`), finds line-of-sight
neighbours and roles, and assembles observations and rewards. The API classes only convert to dicts
(PettingZoo) or keep the stacked arrays (Gymnasium).

    config = SwarmEnvConfig(backend="pointmass", n_drones=10, task="aggregate")
    core = SwarmCore(config)
    obs, info = core.reset(np.random.default_rng(0))
    step = core.step(actions)                    # StepResult with obs, reward, terms, terminated, ...

Robustness (all optional, drawn from the episode's generator so that the same seed gives the same episode):
``comms`` makes the negotiation radio lossy and late (:class:`~herdsim.controllers.comms.LossyNegotiator`);
``sensing`` puts noise and a field of view on what each drone measures, hence on its observation
(:class:`~herdsim.controllers.sensing.SensingModel`, the same model as the scripted controllers' hook);
``failures`` cuts drones out at given times (:mod:`herdsim.envs.faults`): they terminate with cause
``"failure"``, leave every graph and the negotiation (the others negotiate on among themselves) and, on
MuJoCo, fall with their motors cut, as in the flight mission.

Bad actions (wrong shape, non-real dtype, NaN or inf) raise ``ValueError`` before anything changes;
with ``invalid_actions="clip"`` non-finite entries are replaced instead (NaN → 0, ±inf → the bound) with
one warning per environment. If the MuJoCo simulation diverges, the step is undone and the episode is
truncated with ``info["truncation_reason"]`` saying why (``"time_limit"`` at the normal end).

Order of one step (this makes the scripted shepherding policy, reading only observations, act exactly
as :class:`~herdsim.controllers.shepherding.ShepherdingController` does from the full state): the
observation at time t already contains the negotiation step from t to t + dt over the graph at t.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from herdsim.controllers.base import SwarmState, check_choice, check_range
from herdsim.controllers.comms import CommsParams, LossyNegotiator
from herdsim.controllers.graph import NeighbourGraph, line_of_sight, metric_graph
from herdsim.controllers.negotiation import NegotiationParams, Negotiator, stable_substeps
from herdsim.controllers.observation_layout import OBS_LIMIT, ObservationLayout, build_observations
from herdsim.controllers.policies import SwarmView
from herdsim.controllers.sensing import SensingModel, SensingParams
from herdsim.envs import metrics
from herdsim.envs.backends import ACTION_TYPES, Backend, PointMassBackend
from herdsim.envs.disturbances import VehicleRandomization, WindConfig
from herdsim.envs.faults import FailureSchedule, RandomFailures
from herdsim.envs.scenarios import SCENARIOS
from herdsim.envs.tasks import (
    REWARD_TERMS,
    TASKS,
    TERMINATION_CAUSES,
    Episode,
    RewardParams,
    StepContext,
    TerminationParams,
    reward_terms,
    terminations,
)

BACKENDS = ("pointmass", "mujoco")
RENDER_MODES = (None, "rgb_array")
INVALID_ACTIONS = ("raise", "clip")
TIME_LIMIT = "time_limit"
"""``truncation_reason`` of an episode that reached ``episode_seconds``."""
STATE_PER_DRONE = 11
"""Entries of :meth:`SwarmCore.state` per drone: p − c (2), v (3), z − z_ref (1), p̂ − p (2),
v̂ − v (2), alive (1); followed by the target velocity (2) and the elapsed fraction of the episode (1)."""


@dataclass(frozen=True)
class SwarmEnvConfig:
    """Everything that defines an environment; the keyword names of ``parallel_env(**config)``.

    Lengths are swarm units (the paper's metres); the simulated world is ``scale`` times larger.
    """

    backend: str = "pointmass"
    """Physics: 'pointmass' (planar double integrators) or 'mujoco' (full quadrotors)."""
    n_drones: int = 10
    """Number of drones n (≥ 2); agents are drone_0 … drone_{n-1}."""
    task: str = "aggregate"
    """A key of :data:`herdsim.envs.tasks.TASKS`: 'aggregate', 'track' or 'mission'."""
    scenario: str | None = None
    """Initial layout, a key of :data:`herdsim.envs.scenarios.SCENARIOS` (None: the task's default)."""
    action_type: str = "acceleration"
    """'acceleration' (both backends); 'attitude' or 'rotor_thrust' (MuJoCo only)."""
    control_rate_hz: float = 50.0
    """Control steps per second (the rate of env.step)."""
    episode_seconds: float | None = None
    """Episode length before truncation, s (None: the task's default)."""
    seed: int | None = None
    """Seed of the first reset when reset() is called without one (None: fresh entropy)."""
    render_mode: str | None = None
    """None or 'rgb_array'."""
    render_size: tuple[int, int] = (480, 360)
    """Frame width and height in pixels."""
    max_acceleration: float = 4.0
    """Bound of each component of the acceleration action, m/s² (as ``herdsim fly``; ≈ g·tan 22°)."""
    altitude: float = 20.0
    """Cruise altitude, swarm units (the paper's flight: 20 m)."""
    sensing_range: float = 8.4
    """r_s: metric neighbours, negotiation links and line-of-sight sectors (paper: 8.4 m)."""
    n_sectors: int = 6
    """Number m of vision sectors."""
    scale: float = 1.0
    """World metres per swarm unit (SPEC §9.4)."""
    negotiation: NegotiationParams | None = None
    """Gains and sub-steps of the onboard negotiation protocol (None: Table 1 gains with the fewest
    sub-steps that are stable for any graph of n drones, ``negotiation.stable_substeps``)."""
    rewards: RewardParams = field(default_factory=RewardParams)
    """Reward weights and scales."""
    termination: TerminationParams = field(default_factory=TerminationParams)
    """Collision distance and arena bounds."""
    metrics_every: int = 0
    """Add ``metrics.snapshot`` to the infos every this many steps (0: only at the episode's end)."""
    flight: Any = None
    """MuJoCo backend only: a ``herdsim.envs.quadrotor.FlightConfig`` (None: its defaults)."""
    comms: CommsParams | None = None
    """The drones' negotiation radio: packet loss, delay, bandwidth (None: ideal, as in the paper)."""
    sensing: SensingParams | None = None
    """The drones' onboard sensing (None: exact and all round, as in the paper): Gaussian noise on each
    measured neighbour offset and relative velocity and on each drone's own horizontal position and
    velocity (σ in swarm units), and a field of view centred on the heading +x. It shapes the observation
    (sector neighbours, the herding flag, own velocity, the centre offsets); the radio and the rewards see
    the true state; state-based scripted policies may read the measured own states (``view(measured=True)``)."""
    failures: FailureSchedule | RandomFailures | None = None
    """Drone failures, motors out (None: none): a ``FailureSchedule`` (agent indices, seconds after the
    start) or ``RandomFailures(fraction, time)`` (drones drawn at each reset). A drone terminates with cause
    'failure' at the end of the first control step that ends at or after its failure time: it leaves
    ``agents``, the graphs and the negotiation, and falls on MuJoCo; it gets no termination penalty."""
    wind: WindConfig | None = None
    """MuJoCo backend only: constant wind and gusts, redrawn from the episode's generator at each reset."""
    vehicles: VehicleRandomization | None = None
    """MuJoCo backend only: per-drone mass, inertia and motor randomisation, redrawn at each reset."""
    invalid_actions: str = "raise"
    """Actions with NaN or inf: 'raise' (ValueError, nothing changes) or 'clip' (NaN → 0, ±inf → the
    bound, one warning). Out-of-bounds finite values are always clipped to the action box."""

    def __post_init__(self) -> None:
        owner = "SwarmEnvConfig"
        check_choice(owner, "backend", self.backend, BACKENDS)
        _check_int(owner, "n_drones", self.n_drones, 2)
        check_choice(owner, "task", self.task, tuple(TASKS))
        if self.scenario is not None:
            check_choice(owner, "scenario", self.scenario, tuple(SCENARIOS))
        check_choice(owner, "action_type", self.action_type, ACTION_TYPES)
        if self.backend == "pointmass" and self.action_type != "acceleration":
            raise ValueError(f"{owner}.action_type = {self.action_type!r} needs backend='mujoco'; "
                             "the point-mass backend has only 'acceleration'")
        check_range(owner, "control_rate_hz", self.control_rate_hz, 0.0, 1000.0, low_open=True)
        if self.episode_seconds is not None:
            check_range(owner, "episode_seconds", self.episode_seconds, 0.0, low_open=True)
            if round(self.episode_seconds * self.control_rate_hz) < 1:
                raise ValueError(f"{owner}.episode_seconds = {self.episode_seconds!r} is shorter than one "
                                 f"control step at control_rate_hz = {self.control_rate_hz}")
        if self.seed is not None:
            _check_int(owner, "seed", self.seed, 0)
        check_choice(owner, "render_mode", self.render_mode, RENDER_MODES)
        if len(self.render_size) != 2:
            raise ValueError(f"{owner}.render_size = {self.render_size!r} is invalid: give (width, height)")
        for value in self.render_size:
            _check_int(owner, "render_size", value, 16)
        check_range(owner, "max_acceleration", self.max_acceleration, 0.0, low_open=True)
        check_range(owner, "altitude", self.altitude, 0.0, low_open=True)
        check_range(owner, "sensing_range", self.sensing_range, 0.0, low_open=True)
        _check_int(owner, "n_sectors", self.n_sectors, 3)
        distance = getattr(self.termination, "collision_distance", 0.0)
        if distance >= self.sensing_range:
            raise ValueError(f"{owner}.termination.collision_distance = {distance!r} must be below "
                             f"sensing_range = {self.sensing_range!r}")
        check_range(owner, "scale", self.scale, 0.0, low_open=True)
        _check_int(owner, "metrics_every", self.metrics_every, 0)
        if self.negotiation is not None and not isinstance(self.negotiation, NegotiationParams):
            raise ValueError(f"{owner}.negotiation must be a NegotiationParams or None, "
                             f"got {type(self.negotiation).__name__}")
        for name, kind in (("rewards", RewardParams), ("termination", TerminationParams)):
            if not isinstance(getattr(self, name), kind):
                got = type(getattr(self, name)).__name__
                raise ValueError(f"{owner}.{name} must be a {kind.__name__}, got {got}")
        for name, kind in (("comms", CommsParams), ("sensing", SensingParams), ("wind", WindConfig),
                           ("vehicles", VehicleRandomization)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise ValueError(f"{owner}.{name} must be a {kind.__name__} or None, got {type(value).__name__}")
        self._check_failures(owner)
        for name in ("flight", "wind", "vehicles"):
            if getattr(self, name) is not None and self.backend != "mujoco":
                raise ValueError(f"{owner}.{name} is only used with backend='mujoco'")
        check_choice(owner, "invalid_actions", self.invalid_actions, INVALID_ACTIONS)

    def _check_failures(self, owner: str) -> None:
        failures = self.failures
        if failures is None:
            return
        if not isinstance(failures, (FailureSchedule, RandomFailures)):
            raise ValueError(f"{owner}.failures must be a FailureSchedule, a RandomFailures or None, "
                             f"got {type(failures).__name__}")
        try:
            count = failures.count(self.n_drones)
        except ValueError as err:  # an index beyond the swarm
            raise ValueError(f"{owner}.failures = {failures!r} is invalid: {err}") from None
        if count > self.n_drones - 2:
            raise ValueError(f"{owner}.failures = {failures!r} is invalid: {count} of n_drones = "
                             f"{self.n_drones} fail, leaving fewer than 2")

    @classmethod
    def from_kwargs(cls, config: SwarmEnvConfig | None = None, **kwargs: Any) -> SwarmEnvConfig:
        """A config from keyword arguments (overriding ``config`` if given); unknown names: ValueError."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise ValueError(f"unknown environment option(s) {unknown}: valid options are {names}")
        base = {} if config is None else {name: getattr(config, name) for name in names}
        return cls(**{**base, **kwargs})

    @property
    def control_dt(self) -> float:
        """Seconds per control step."""
        return 1.0 / self.control_rate_hz

    @property
    def episode_length(self) -> float:
        """Episode length in s: ``episode_seconds``, or the task's default when it is None."""
        if self.episode_seconds is not None:
            return self.episode_seconds
        return TASKS[self.task]().default_seconds(self.n_drones, self.backend, self.altitude)

    @property
    def negotiation_params(self) -> NegotiationParams:
        """``negotiation``, or Table 1 gains with ``stable_substeps`` sub-steps when it is None."""
        if self.negotiation is not None:
            return self.negotiation
        base = NegotiationParams()
        return replace(base, substeps=stable_substeps(self.n_drones, self.control_dt, base))


def _check_int(owner: str, name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be an integer >= {low}")


def make_backend(config: SwarmEnvConfig) -> Backend:
    """The backend named by ``config.backend`` (MuJoCo is imported only when asked for)."""
    if config.backend == "pointmass":
        return PointMassBackend(config.n_drones, config.control_dt, config.max_acceleration * config.scale)
    from herdsim.envs.backends import MuJoCoBackend

    return MuJoCoBackend(config.n_drones, config.control_dt, config.max_acceleration * config.scale,
                         config.flight, wind=config.wind, vehicles=config.vehicles)


def live_graph(positions: np.ndarray, alive: np.ndarray, radius: float) -> NeighbourGraph:
    """Metric graph within ``radius`` among the live drones, over all n nodes (the others are isolated).

    Args:
        positions: ``(n, 2)`` positions.
        alive: ``(n,)`` bool.
        radius: r_s.
    """
    n = positions.shape[0]
    if alive.all():
        return metric_graph(positions, radius)
    index = np.flatnonzero(alive)
    if index.size < 2:
        empty = np.zeros(0, dtype=np.int64)
        return NeighbourGraph(n, empty, empty, np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    g = metric_graph(positions[index], radius)
    return NeighbourGraph(n, index[g.i], index[g.j], g.offset, g.distance, g.azimuth)


def without(graph: NeighbourGraph, alive: np.ndarray) -> NeighbourGraph:
    """``graph`` with every edge touching a dead drone removed."""
    keep = alive[graph.i] & alive[graph.j]
    return graph if keep.all() else graph.subset(np.flatnonzero(keep))


@dataclass(frozen=True, eq=False)
class StepResult:
    """One step of the batched core (arrays over all n drones).

    Attributes:
        obs: ``(n, obs_dim)`` float32 (rows of drones that did not act are zero).
        reward: ``(n,)`` float64, the sum of ``terms``.
        terms: ``(len(REWARD_TERMS), n)`` float64, the reward terms in :data:`REWARD_TERMS` order.
        acted: ``(n,)`` bool, drones alive at the start of the step (those whose results count).
        terminated: ``(n,)`` bool, drones that terminated in this step (for any cause, failures included).
        causes: termination cause (:data:`TERMINATION_CAUSES`) → ``(n,)`` bool.
        truncated: True when the time limit is reached.
        info: episode-level info (``metrics`` at the end, or every ``metrics_every`` steps).
    """

    obs: np.ndarray
    reward: np.ndarray
    terms: np.ndarray
    acted: np.ndarray
    terminated: np.ndarray
    causes: dict[str, np.ndarray]
    truncated: bool
    info: dict[str, Any]


class SwarmCore:
    """Arrays-in, arrays-out swarm environment over one backend (see the module docstring).

    Args:
        config: the environment configuration.
    """

    def __init__(self, config: SwarmEnvConfig) -> None:
        self.config = config
        self.n = config.n_drones
        self.dt = config.control_dt
        self.task = TASKS[config.task]()
        self.max_steps = max(1, round(config.episode_length * config.control_rate_hz))
        self.layout = ObservationLayout(config.n_sectors)
        self.backend = make_backend(config)
        low, high = self.backend.action_bounds(config.action_type)
        if config.action_type == "acceleration":
            low, high = low / config.scale, high / config.scale
        self.action_low, self.action_high = low.astype(np.float32), high.astype(np.float32)
        self.obs_low, self.obs_high = self.layout.bounds()
        self.negotiator = Negotiator(config.negotiation_params)
        self.sensing: SensingModel | None = None
        """The episode's sensing model (None: exact sensing)."""
        self.episode: Episode | None = None
        self.time = 0.0
        self.steps = 0
        self.alive = np.zeros(self.n, dtype=bool)
        self.fail_time = np.full(self.n, np.inf)
        """``(n,)`` failure time of each drone in this episode, s (inf: never fails)."""
        self.failed = np.zeros(self.n, dtype=bool)
        """``(n,)`` bool, drones terminated by a failure so far."""
        self._velocities = np.zeros((self.n, 3))
        self._positions = np.zeros((self.n, 3))
        self._herding = np.zeros(self.n, dtype=bool)
        self._measured: tuple[np.ndarray, np.ndarray] | None = None
        self._los: NeighbourGraph | None = None
        self.context: StepContext | None = None
        """The last step's arrays (positions, graphs, terminations), for diagnostics and benchmarks."""
        self._obs: np.ndarray | None = None
        self._ended: str | None = None
        self._warned_invalid = False

    @property
    def act_dim(self) -> int:
        return int(self.action_low.shape[0])

    @property
    def obs_dim(self) -> int:
        return self.layout.size

    @property
    def state_size(self) -> int:
        return STATE_PER_DRONE * self.n + 3

    @property
    def los(self) -> NeighbourGraph | None:
        """The current line-of-sight graph over the live drones."""
        return self._los

    @property
    def herding(self) -> np.ndarray:
        """``(n,)`` bool role flags ς of the current observation (False for dead drones)."""
        return self._herding

    @property
    def ground(self) -> float | None:
        """Landed height in swarm units, or None where drones start airborne."""
        g = self.backend.ground
        return None if g is None else g / self.config.scale

    # ------------------------------------------------------------------------------------------------

    def reset(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a new episode from ``rng``; returns ``(obs (n, obs_dim), info)``."""
        c = self.config
        self.episode = self.task.episode(rng, n=self.n, scenario=c.scenario, r_s=c.sensing_range,
                                         altitude=c.altitude, ground=self.ground)
        self.backend.reset(self.episode.positions * c.scale, rng)
        self.time, self.steps = 0.0, 0
        self.alive = np.ones(self.n, dtype=bool)
        self.failed = np.zeros(self.n, dtype=bool)
        if c.failures is not None:  # a random set of failing drones is drawn from the episode's generator
            self.fail_time = c.failures.schedule(self.n, rng).failure_times(self.n)
        ideal = c.sensing is None or c.sensing.ideal  # exact sensing draws nothing: the same episode as None
        self.sensing = None if ideal else SensingModel(c.sensing, rng)
        self._read_state()
        xy = self._positions[:, :2]
        reference = self.episode.reference
        informed = self.episode.informed if reference is not None else None
        if c.comms is not None:  # a lossy radio draws its packet fates from the episode's generator
            self.negotiator = LossyNegotiator(c.negotiation_params, c.comms, rng)
        self.negotiator.reset(xy, informed=informed, reference=reference)
        graph = metric_graph(xy, c.sensing_range)
        if self.negotiator.params.init_time > 0:
            self.negotiator.initialise(graph, 0.0, self.dt)
        obs = self._observe(graph, self._altitude_error())
        self._obs, self._ended = obs, None
        return obs, self._episode_info(force=False)

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance one control step under ``(n, act_dim)`` actions (clipped to the bounds; rows of dead
        drones ignored). Bad actions raise ``ValueError`` and change nothing (see the module docstring)."""
        if self.episode is None:
            raise RuntimeError("SwarmCore.step called before reset()")
        if self._ended is not None:
            raise RuntimeError(f"the episode was truncated ({self._ended}); call reset() first")
        c = self.config
        action = np.clip(self._checked_actions(actions), self.action_low, self.action_high)
        action[~self.alive] = 0.0
        if c.action_type == "acceleration":
            gate = self.task.horizontal_gate(self._positions[:, 2], c.altitude, self.ground)
            if not gate.all():
                action[~gate] = 0.0
            if c.scale != 1.0:
                action *= c.scale
        z_ref = self.task.altitude_reference(self.time, self.episode, c.altitude)
        velocity_before = self._velocities[:, :2]
        unstable = self.backend.apply(action, c.action_type, z_ref * c.scale)
        if unstable is not None:
            return self._truncate(unstable)
        self.time = self.steps * self.dt + self.dt
        self.steps += 1
        self._read_state()
        xy = self._positions[:, :2]
        acted = self.alive.copy()
        graph = live_graph(xy, acted, c.sensing_range)
        failing = acted & (self.fail_time <= self.time + 1e-9) if c.failures is not None else None
        causes = terminations(xy, self._positions[:, 2], self.backend.crashed(), acted, graph, c.termination,
                              failing)
        terminated = np.logical_or.reduce([causes[cause] for cause in TERMINATION_CAUSES])
        if terminated.any():
            self.alive &= ~terminated
            self.failed |= causes["failure"]
            self.backend.freeze(terminated)  # point mass: at rest; MuJoCo: motors cut, the drone falls
            graph = without(graph, self.alive)  # the others negotiate on among themselves
        altitude_error = self._altitude_error()
        obs = self._observe(graph, altitude_error)
        target = self.task.target(self.time, self.episode, xy, self.alive)
        ctx = StepContext(
            positions=xy, velocities=self._velocities[:, :2],
            acceleration=(self._velocities[:, :2] - velocity_before) / self.dt,
            altitude_error=altitude_error, graph=graph, los=self._los, acted=acted, alive=self.alive,
            terminated=terminated & ~causes["failure"],  # a failure is not the policy's doing: no penalty
            target=target, max_acceleration=c.max_acceleration,
        )
        self.context = ctx
        terms = reward_terms(ctx, c.rewards, c.sensing_range)
        reward = terms.sum(axis=0)
        truncated = self.steps >= self.max_steps
        ended = truncated or not self.alive.any()
        self._obs = obs
        info = self._episode_info(ended)
        if truncated:
            info["truncation_reason"] = TIME_LIMIT
        return StepResult(obs, reward, terms, acted, terminated, causes, truncated, info)

    def _checked_actions(self, actions: object) -> np.ndarray:
        """``(n, act_dim)`` float copy of ``actions``; ``ValueError`` naming the problem (nothing changed)."""
        n, k = self.n, self.act_dim
        try:
            arr = np.asarray(actions)
        except ValueError as err:  # ragged nested sequences
            raise ValueError(f"actions are not a numeric ({n}, {k}) array: {err}") from None
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"actions must hold real numbers (int or float), got dtype {arr.dtype}")
        if arr.shape != (n, k):
            raise ValueError(f"actions must have shape ({n}, {k}); got {arr.shape}")
        action = arr.astype(float)
        bad = self.alive & ~np.isfinite(action).all(axis=1)
        if bad.any():
            names = [f"drone_{i}" for i in np.flatnonzero(bad)[:10]]
            if self.config.invalid_actions == "raise":
                raise ValueError(f"actions contain NaN or inf for {names}; nothing was changed "
                                 "(invalid_actions='clip' replaces them instead)")
            if not self._warned_invalid:
                self._warned_invalid = True
                warnings.warn(f"actions contain NaN or inf (first for {names}): NaN is replaced by 0 and inf by "
                              "the action bound (invalid_actions='clip'; warned once)", RuntimeWarning,
                              stacklevel=4)
            action = np.nan_to_num(action, nan=0.0)
        return action

    def _truncate(self, reason: str) -> StepResult:
        """End the episode without a step (the backend could not advance): last observation, zero reward."""
        self._ended = reason
        zeros = np.zeros(self.n)
        none = np.zeros(self.n, dtype=bool)
        info = self._episode_info(force=True)
        info["truncation_reason"] = reason
        return StepResult(self._obs, zeros, np.zeros((len(REWARD_TERMS), self.n)), self.alive.copy(), none,
                          {cause: none.copy() for cause in TERMINATION_CAUSES}, True, info)

    # ------------------------------------------------------------------------------------------------

    def _read_state(self) -> None:
        scale = self.config.scale  # the backend returns new arrays: scaled in place
        self._positions, self._velocities = self.backend.positions(), self.backend.velocities()
        if scale != 1.0:
            self._positions /= scale
            self._velocities /= scale

    def _altitude_error(self) -> np.ndarray:
        z_ref = self.task.altitude_reference(self.time, self.episode, self.config.altitude)
        return self._positions[:, 2] - z_ref

    def _observe(self, graph: NeighbourGraph, altitude_error: np.ndarray) -> np.ndarray:
        """Negotiate over ``graph`` from t to t + dt, find roles, build observations."""
        centre = self.negotiator.step(graph, self.time, self.dt)
        self._los, herding = line_of_sight(graph, self.config.n_sectors)  # the true one scores the step
        if self.sensing is not None:
            return self._sensed_observations(graph, centre, altitude_error)
        self._herding = herding & self.alive
        return build_observations(self.layout, self._velocities, altitude_error, centre,
                                  self._positions[:, :2], self._los, self._herding, self.alive)

    def _sensed_observations(self, graph: NeighbourGraph, centre: Any, altitude_error: np.ndarray) -> np.ndarray:
        """Observations from measurements (``SensingModel``): the sensed graph gives the line-of-sight
        sectors and roles, noisy own position and velocity the centre offsets, and the sector velocities
        are measured relative velocities. The same quantities as ``ShepherdingController`` with sensing."""
        m, alive, true_v = self.config.n_sectors, self.alive, self._velocities[:, :2]
        seen = self.sensing.perceive(SwarmState(self._positions[:, :2], true_v, self.time), graph, 0.0)
        los, herding = line_of_sight(seen.graph, m)
        self._herding = herding & alive
        self._measured = (seen.positions, seen.velocities)
        velocities = self._velocities.copy()
        velocities[:, :2] = seen.velocities
        relative = self.sensing.relative_velocities(los, true_v)  # v_j − v_i plus the measurement noise
        return build_observations(self.layout, velocities, altitude_error, centre, seen.positions, los,
                                  self._herding, alive, measured_relative=relative)

    def _episode_info(self, force: bool) -> dict[str, Any]:
        every = self.config.metrics_every
        if not (force or (every and self.steps % every == 0)) or self.alive.sum() < 2:
            return {}
        return {"metrics": self.metrics()}

    def metrics(self) -> dict[str, float]:
        """``metrics.snapshot`` of the live drones now; undefined (NaN) entries are left out."""
        live = self.alive
        p_ref, v_ref = self.task.target(self.time, self.episode, self._positions[:, :2], live)
        if self.episode.reference is None:
            p_ref = self.episode.centroid
        centre = self.negotiator.centre
        snap = metrics.snapshot(
            self._positions[live, :2], self._velocities[live, :2], self.config.sensing_range,
            herding=self._herding[live], p_hat=centre.p_hat[live], v_hat=centre.v_hat[live], p_ref=p_ref,
            v_ref=v_ref,
        )
        snap["alive"] = float(live.sum())
        if self.config.failures is not None:
            snap["failed"] = float(self.failed.sum())
        return {k: v for k, v in snap.items() if math.isfinite(v)}

    # ------------------------------------------------------------------------------------------------

    def state(self) -> np.ndarray:
        """Global state for centralised critics, ``(state_size,)`` float32 (see :data:`STATE_PER_DRONE`)."""
        p_c, v_c = self.task.target(self.time, self.episode, self._positions[:, :2], self.alive)
        centre = self.negotiator.centre
        per_drone = np.column_stack([
            self._positions[:, :2] - p_c, self._velocities, self._altitude_error(),
            centre.p_hat - self._positions[:, :2], centre.v_hat - self._velocities[:, :2], self.alive,
        ])
        per_drone[~self.alive] = 0.0
        tail = np.array([*v_c, min(1.0, self.steps / self.max_steps)])
        out = np.concatenate([per_drone.ravel(), tail]).astype(np.float32)
        return np.clip(out, -OBS_LIMIT, OBS_LIMIT, out=out)

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` float32 bounds of :meth:`state`."""
        low = np.full(self.state_size, -OBS_LIMIT, dtype=np.float32)
        high = np.full(self.state_size, OBS_LIMIT, dtype=np.float32)
        low[STATE_PER_DRONE - 1:-3:STATE_PER_DRONE] = 0.0  # alive flags
        high[STATE_PER_DRONE - 1:-3:STATE_PER_DRONE] = 1.0
        low[-1], high[-1] = 0.0, 1.0
        return low, high

    def view(self, measured: bool = False) -> SwarmView:
        """The full state, for scripted policies that need more than the local observation.

        Args:
            measured: with ``sensing``, give each drone's own measured position and velocity (those of
                the current observation) instead of the true ones: what a state-based law sees when the
                drones share their own estimates. Per-neighbour noise and the field of view reach only
                the observation.
        """
        positions, velocities = self._positions[:, :2], self._velocities[:, :2]
        if measured and self._measured is not None:
            positions, velocities = self._measured
        return SwarmView(
            positions=positions.copy(), velocities=velocities.copy(),
            alive=self.alive.copy(), time=self.time, dt=self.dt, informed=self.episode.informed,
            reference=self.episode.reference,
        )

    def render(self) -> np.ndarray:
        """``(height, width, 3)`` uint8 frame (MuJoCo: the same renderer as ``herdsim fly``)."""
        width, height = self.config.render_size
        target = None
        if self.episode is not None:
            target = self.task.target(self.time, self.episode, self._positions[:, :2], self.alive)[0]
            target = target * self.config.scale
        return self.backend.render(width, height, self._herding, target)

    def close(self) -> None:
        self.backend.close()


__all__ = [
    "BACKENDS",
    "REWARD_TERMS",
    "TERMINATION_CAUSES",
    "StepResult",
    "SwarmCore",
    "SwarmEnvConfig",
    "live_graph",
    "make_backend",
]


class CoreBackedEnv:
    """``state()``, ``render()`` and ``close()`` of an env wrapping a :class:`SwarmCore` (mixed into the
    PettingZoo and the Gymnasium env, before their API base class)."""

    core: SwarmCore
    render_mode: str | None

    def state(self) -> np.ndarray:
        """Global state of the swarm (for centralised critics)."""
        return self.core.state()

    def render(self) -> np.ndarray | None:
        """An ``(H, W, 3)`` uint8 frame with ``render_mode="rgb_array"``, else None."""
        return None if self.render_mode is None else self.core.render()

    def close(self) -> None:
        self.core.close()
