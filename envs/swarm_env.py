"""The environments' one configuration object, :class:`SwarmEnvConfig`, and its validation.

Every env (PettingZoo, Gymnasium single and vector) and the batched core (:mod:`herdsim.envs.core`) take
a ``SwarmEnvConfig``; its fields are the keyword names of ``parallel_env(**config)`` and
``gymnasium.make(id, **config)``. Each field is validated on construction (a ``ValueError`` naming the
field, its value and the allowed range).

Robustness (all optional, drawn from the episode's generator so that the same seed gives the same episode):
``comms`` makes the negotiation radio lossy and late (:class:`~herdsim.controllers.comms.LossyNegotiator`);
``sensing`` puts noise and a field of view on what each drone measures, hence on its observation
(:class:`~herdsim.controllers.sensing.SensingModel`, the same model as the scripted controllers' hook);
``failures`` cuts drones out at given times (:mod:`herdsim.envs.benchmark.faults`): they terminate with cause
``"failure"``, leave every graph and the negotiation (the others negotiate on among themselves) and, on
MuJoCo, fall with their motors cut, as in the flight mission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from herdsim.controllers.base import PAPER, SwarmSpec, check_choice, check_range
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.negotiation import MAX_SUBSTEPS, NegotiationParams, stable_substeps
from herdsim.controllers.sensing import SensingParams
from herdsim.envs.backends import ACTION_TYPES
from herdsim.envs.benchmark.faults import FailureSchedule, RandomFailures
from herdsim.envs.benchmark.layouts import as_positions, check_spacing
from herdsim.envs.benchmark.scenarios import RSA_JAMMING_COVERAGE, SCENARIOS, scenario_parameters
from herdsim.envs.benchmark.tasks import (
    TASKS,
    RewardParams,
    TerminationParams,
    TrackTask,
)
from herdsim.envs.physics.disturbances import VehicleRandomization, WindConfig

BACKENDS = ("pointmass", "mujoco")
RENDER_MODES = (None, "rgb_array")
INVALID_ACTIONS = ("raise", "clip")
CLOCKS = ("steps", "sum")
TIME_LIMIT = "time_limit"
"""``truncation_reason`` of an episode that reached ``episode_seconds``."""
LIMITS = {
    "n_drones": (2, 10_000),
    "control_rate_hz": (1.0, 1000.0),
    "episode_seconds": (0.0, 86_400.0),
    "render_size": (16, 4096),
    "max_acceleration": (0.0, 100.0),
    "altitude": (0.0, 1000.0),
    "sensing_range": (0.0, 1000.0),
    "n_sectors": (3, 36),
    "scale": (1e-3, 1e3),
}
"""Allowed ranges of the numeric :class:`SwarmEnvConfig` fields (``(0.0, x)``: above 0, open); each is a
range that runs: a config inside them resets and steps (MuJoCo: at most ``quadrotor.MAX_DRONES`` drones)."""
MAX_EPISODE_STEPS = 10_000_000
"""Most control steps in an episode (``episode_seconds`` or the task's default, times the rate)."""
MAX_INIT_SUBSTEPS = 500_000
"""Most negotiation sub-steps of the initialisation phase (``negotiation.init_time`` at the control rate)."""
MAX_COMMS_MESSAGES = 2_000_000
"""Most broadcasts a lossy, late radio (``comms``) keeps: its delay window in sub-steps times the drones."""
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
    """Number of drones n, in [2, 10 000] (MuJoCo: at most ``quadrotor.MAX_DRONES``); agents are drone_0 …
    drone_{n-1}. Scenario 'case4' (a ring) needs enough drones to be connected at ``sensing_range``."""
    task: str = "aggregate"
    """A key of :data:`herdsim.envs.benchmark.tasks.TASKS`: 'aggregate', 'track' or 'mission'."""
    scenario: str | None = None
    """Initial layout, a key of :data:`herdsim.envs.benchmark.scenarios.SCENARIOS` (None: the task's default)."""
    action_type: str = "acceleration"
    """'acceleration' (both backends); 'attitude' or 'rotor_thrust' (MuJoCo only)."""
    control_rate_hz: float = 50.0
    """Control steps per second (the rate of env.step), in [1, 1000] Hz; MuJoCo: a whole number of physics
    steps. The default negotiation's sub-steps per control step must not exceed ``MAX_SUBSTEPS``."""
    episode_seconds: float | None = None
    """Episode length before truncation, s, in (0, 86 400] and at most ``MAX_EPISODE_STEPS`` control steps
    (None: the task's default)."""
    seed: int | None = None
    """Seed of the first reset when reset() is called without one, an integer ≥ 0 (None: fresh entropy)."""
    render_mode: str | None = None
    """None or 'rgb_array'."""
    render_size: tuple[int, int] = (480, 360)
    """Frame width and height in pixels, a tuple of two integers in [16, 4096]."""
    max_acceleration: float = PAPER.a_max
    """Bound of each component of the acceleration action, m/s², in (0, 100] (as ``herdsim fly``; ≈ g·tan 22°)."""
    altitude: float = 20.0
    """Cruise altitude, swarm units, in (0, 1000] (the paper's flight: 20 m)."""
    sensing_range: float = PAPER.r_s
    """r_s: metric neighbours, negotiation links and line-of-sight sectors (paper: 8.4 m), in (0, 1000] and
    at least the spacing of the scenario's start (6 m; case 2: 8.4 m)."""
    n_sectors: int = PAPER.n_sectors
    """Number m of vision sectors, in [3, 36]."""
    scale: float = 1.0
    """World metres per swarm unit (SPEC §9.4), in [0.001, 1000]."""
    negotiation: NegotiationParams | None = None
    """Gains and sub-steps of the onboard negotiation protocol (None: Table 1 gains with the fewest
    sub-steps that are stable for any graph of n drones, ``negotiation.stable_substeps``). Its
    ``init_time > 0`` is the negotiation-first phase, the one option of every runner: at each reset the
    drones negotiate, held still, until their estimates agree within ``init_tolerance`` or ``init_time`` s
    have passed (``SwarmCore.init_seconds`` reports how long; ``study.simulate(initialise=True)``
    refuses to ask for it with a zero time)."""
    rewards: RewardParams = field(default_factory=RewardParams)
    """Reward weights and scales."""
    termination: TerminationParams = field(default_factory=TerminationParams)
    """Collision distance and arena bounds (``TerminationParams(enabled=False)``: no terminations but failures,
    as in the paper's numerical study)."""
    metrics_every: int = 0
    """Add ``metrics.snapshot`` to the infos every this many steps (0: only at the episode's end), an integer
    in [0, ``MAX_EPISODE_STEPS``]."""
    flight: Any = None
    """MuJoCo backend only: a ``herdsim.envs.physics.quadrotor.FlightConfig`` (None: its defaults)."""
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
    positions: Any = None
    """A user's start layout (None: the scenario's, drawn per episode): an ``(n_drones, 2)`` or
    ``(n_drones, 3)`` array of finite numbers, swarm units, no two drones closer than
    ``termination.collision_distance``; every reset starts there (the informed drones and the faults are
    still drawn per episode). The third column is not used: start heights are the task's. Stored as a
    tuple of rows; read it as an array with ``start_positions``; files:
    ``herdsim.envs.benchmark.layouts.load_positions``."""
    task_params: Any = None
    """The task with non-default fields, an instance of ``TASKS[task]`` (e.g. ``MissionTask(aggregate_seconds=35)``;
    None: the task's defaults)."""
    informed: Any = None
    """Which drones know the reference, an ``(n_drones,)`` bool mask with at least one True, for the tasks
    with a reference ('track', 'mission'); None: the task draws its ``informed_fraction`` at random per
    episode. Given, every episode uses it (e.g. a scenario's own mask; ``herdsim repro``). Stored as a tuple."""
    clock: str = "steps"
    """How each world's episode time advances: 'steps' (from the step count, so it lands on the control
    grid: a failure at 5 s shows at t = 5.0) or 'sum' (t += dt every step, the clock of the paper's
    numerical study as ``herdsim repro`` runs it: its sums drift by ~1e-13 s over 10⁴ steps, and the
    tracking run, whose reference is sampled at these times, is sensitive to that last bit)."""
    clip_actions: bool = True
    """True: finite actions are clipped to the action box (±``max_acceleration``). False (point-mass backend
    only): they act unclipped, as the paper's unsaturated laws do in its numerical study (``herdsim repro``:
    Olfati-Saber's and the shepherding law's start-up accelerations exceed any a_max); the action box then
    only scales the effort reward."""

    def __post_init__(self) -> None:
        owner = "SwarmEnvConfig"
        check_choice(owner, "backend", self.backend, BACKENDS)
        _check_int(owner, "n_drones", self.n_drones, *LIMITS["n_drones"])
        check_choice(owner, "task", self.task, tuple(TASKS))
        if self.scenario is not None:
            check_choice(owner, "scenario", self.scenario, tuple(SCENARIOS))
        check_choice(owner, "action_type", self.action_type, ACTION_TYPES)
        if self.backend == "pointmass" and self.action_type != "acceleration":
            raise ValueError(f"{owner}.action_type = {self.action_type!r} needs backend='mujoco'; "
                             "the point-mass backend has only 'acceleration'")
        check_range(owner, "control_rate_hz", self.control_rate_hz, *LIMITS["control_rate_hz"])
        if self.episode_seconds is not None:
            check_range(owner, "episode_seconds", self.episode_seconds, *LIMITS["episode_seconds"], low_open=True)
            if round(self.episode_seconds * self.control_rate_hz) < 1:
                raise ValueError(f"{owner}.episode_seconds = {self.episode_seconds!r} is shorter than one "
                                 f"control step at control_rate_hz = {self.control_rate_hz}")
        if self.seed is not None:
            check_seed(f"{owner}.seed", self.seed)
        check_choice(owner, "render_mode", self.render_mode, RENDER_MODES)
        if not isinstance(self.render_size, (tuple, list)) or len(self.render_size) != 2:
            raise ValueError(f"{owner}.render_size = {self.render_size!r} is invalid: give (width, height), two "
                             f"integers in [{LIMITS['render_size'][0]}, {LIMITS['render_size'][1]}]")
        for value in self.render_size:
            _check_int(owner, "render_size", value, *LIMITS["render_size"])
        check_range(owner, "max_acceleration", self.max_acceleration, *LIMITS["max_acceleration"], low_open=True)
        check_range(owner, "altitude", self.altitude, *LIMITS["altitude"], low_open=True)
        check_range(owner, "sensing_range", self.sensing_range, *LIMITS["sensing_range"], low_open=True)
        _check_int(owner, "n_sectors", self.n_sectors, *LIMITS["n_sectors"])
        distance = getattr(self.termination, "collision_distance", 0.0)
        if distance >= self.sensing_range:
            raise ValueError(f"{owner}.termination.collision_distance = {distance!r} must be below "
                             f"sensing_range = {self.sensing_range!r}")
        check_range(owner, "scale", self.scale, *LIMITS["scale"])
        _check_int(owner, "metrics_every", self.metrics_every, 0, MAX_EPISODE_STEPS)
        if self.negotiation is not None and not isinstance(self.negotiation, NegotiationParams):
            raise ValueError(f"{owner}.negotiation = {self.negotiation!r} is invalid: it must be a "
                             "NegotiationParams or None")
        for name, kind in (("rewards", RewardParams), ("termination", TerminationParams)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{owner}.{name} = {getattr(self, name)!r} is invalid: it must be a {kind.__name__}")
        for name, kind in (("comms", CommsParams), ("sensing", SensingParams), ("wind", WindConfig),
                           ("vehicles", VehicleRandomization)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be a {kind.__name__} or None")
        self._check_failures(owner)
        for name in ("flight", "wind", "vehicles"):
            if getattr(self, name) is not None and self.backend != "mujoco":
                raise ValueError(f"{owner}.{name} is only used with backend='mujoco'")
        check_choice(owner, "invalid_actions", self.invalid_actions, INVALID_ACTIONS)
        self._check_task_params(owner)
        self._check_positions(owner)
        self._check_informed(owner)
        check_choice(owner, "clock", self.clock, CLOCKS)
        if not isinstance(self.clip_actions, (bool, np.bool_)):
            raise ValueError(f"{owner}.clip_actions = {self.clip_actions!r} is invalid: it must be True or False")
        if not self.clip_actions and self.backend != "pointmass":
            raise ValueError(f"{owner}.clip_actions = False needs backend='pointmass' (a quadrotor's commands are "
                             "bounded by its actuators)")
        if self.positions is None:  # the scenario's layout is drawn: it must fit
            self._check_layout(owner)
        self._check_counts(owner)
        if self.backend == "mujoco":
            self._check_flight(owner)

    def _check_task_params(self, owner: str) -> None:
        kind = TASKS[self.task]
        if self.task_params is not None and type(self.task_params) is not kind:
            raise ValueError(f"{owner}.task_params = {self.task_params!r} is invalid for task = {self.task!r}: it "
                             f"must be a {kind.__name__} or None")

    def _check_positions(self, owner: str) -> None:
        if self.positions is None:
            return
        if self.scenario is not None:
            raise ValueError(f"{owner}.positions and {owner}.scenario = {self.scenario!r} are both set: give one "
                             "start layout")
        positions = as_positions(self.positions, self.n_drones, f"{owner}.positions")
        check_spacing(positions, self.termination.collision_distance, f"{owner}.positions",
                      "termination.collision_distance")
        object.__setattr__(self, "positions", tuple(tuple(row) for row in positions.tolist()))

    def _check_informed(self, owner: str) -> None:
        if self.informed is None:
            return
        if not issubclass(TASKS[self.task], TrackTask):
            raise ValueError(f"{owner}.informed is set but task = {self.task!r} has no reference: give it for "
                             "'track' or 'mission', or leave it None")
        mask = np.asarray(self.informed)
        if mask.dtype != bool or mask.shape != (self.n_drones,):
            raise ValueError(f"{owner}.informed is invalid: it must be an (n_drones,) = ({self.n_drones},) bool "
                             f"mask, got dtype {mask.dtype} shape {mask.shape}")
        if not mask.any():
            raise ValueError(f"{owner}.informed is invalid: at least one drone must know the reference")
        object.__setattr__(self, "informed", tuple(bool(x) for x in mask))

    @property
    def start_informed(self) -> np.ndarray | None:
        """``informed`` as an ``(n_drones,)`` bool array (a new one), or None."""
        return None if self.informed is None else np.array(self.informed, dtype=bool)

    @property
    def start_positions(self) -> np.ndarray | None:
        """``positions`` as an ``(n_drones, 2 or 3)`` float array (a new one), or None."""
        return None if self.positions is None else np.array(self.positions, dtype=float)

    @property
    def task_object(self):
        """The task of this config: ``task_params``, or ``TASKS[task]()`` with its defaults."""
        return TASKS[self.task]() if self.task_params is None else self.task_params

    def _check_layout(self, owner: str) -> None:
        """The task's start layout can be drawn at this size and sensing range (else reset() would fail)."""
        name = self.scenario or TASKS[self.task].default_scenario
        params = scenario_parameters(name)
        if "spacing" in params and params["spacing"] > self.sensing_range:  # an attachment cloud
            raise ValueError(f"{owner}.sensing_range = {self.sensing_range!r} is invalid for scenario {name!r}: it "
                             f"places drones {params['spacing']} apart, so sensing_range must be >= "
                             f"{params['spacing']} (range [{params['spacing']}, {LIMITS['sensing_range'][1]}])")
        if "r_inner" in params:  # the ring of case 4
            low, high = ring_size_range(params["r_inner"], params["r_outer"], params["min_spacing"],
                                        self.sensing_range)
            if not low <= self.n_drones <= high:
                raise ValueError(
                    f"{owner}.n_drones = {self.n_drones!r} is invalid for scenario {name!r} at sensing_range = "
                    f"{self.sensing_range!r}: its ring {params['r_inner']}-{params['r_outer']} m holds a connected "
                    f"random layout of n drones for n in [{low}, {high}]" if low <= high else
                    f"{owner}.sensing_range = {self.sensing_range!r} is too short for scenario {name!r}: no "
                    f"connected layout of its ring fits (n_drones = {self.n_drones!r}); raise sensing_range")

    def _check_counts(self, owner: str) -> None:
        """Derived counts (episode steps, negotiation sub-steps) stay within ranges that run."""
        try:
            seconds = self.episode_length
        except ValueError as err:  # a task that cannot size its episode from these values
            raise ValueError(f"{owner}.episode_seconds = None is invalid here: {err}") from None
        steps = round(seconds * self.control_rate_hz)
        if not steps <= MAX_EPISODE_STEPS:
            field_name = "episode_seconds" if self.episode_seconds is not None else "altitude"
            raise ValueError(f"{owner}.{field_name} = {getattr(self, field_name)!r} is invalid: the episode of "
                             f"{seconds:g} s at control_rate_hz = {self.control_rate_hz!r} has {steps} control "
                             f"steps; the most is {MAX_EPISODE_STEPS}")
        params = self.negotiation or NegotiationParams()
        substeps = params.substeps if self.negotiation else stable_substeps(self.n_drones, self.control_dt, params)
        if substeps > MAX_SUBSTEPS:
            raise ValueError(f"{owner}.control_rate_hz = {self.control_rate_hz!r} is invalid for n_drones = "
                             f"{self.n_drones}: the stable negotiation needs {substeps} sub-steps per control "
                             f"step, the most is {MAX_SUBSTEPS}; raise control_rate_hz or give negotiation="
                             "NegotiationParams(substeps=...)")
        init = math.ceil(params.init_time * self.control_rate_hz - 1e-9) * substeps
        if init > MAX_INIT_SUBSTEPS:
            raise ValueError(f"{owner}.negotiation.init_time = {params.init_time!r} is invalid: the initialisation "
                             f"phase would run {init} negotiation sub-steps ({substeps} per control step at "
                             f"control_rate_hz = {self.control_rate_hz!r}); the most is {MAX_INIT_SUBSTEPS}")
        if self.comms is not None and not self.comms.ideal:  # the radio keeps every broadcast of its delay window
            h = self.control_dt / substeps
            lag = self.comms.max_lag(h)
            kept = (lag + 1) * self.n_drones
            if kept > MAX_COMMS_MESSAGES:
                name = "delay" if self.comms.delay >= self.comms.jitter else "jitter"
                raise ValueError(f"{owner}.comms.{name} = {getattr(self.comms, name)!r} is invalid: the radio would "
                                 f"keep {kept} broadcasts (messages up to {lag * h:g} s old in sub-steps of {h:g} s, "
                                 f"times {self.n_drones} drones); the most is {MAX_COMMS_MESSAGES}")

    def _check_flight(self, owner: str) -> None:
        """The MuJoCo backend's ``FlightConfig`` at this size and control rate is valid."""
        from herdsim.envs.physics.quadrotor import MAX_DRONES, FlightConfig

        flight = self.flight
        if flight is not None and not isinstance(flight, FlightConfig):
            raise ValueError(f"{owner}.flight = {flight!r} is invalid: it must be a herdsim.envs.physics.quadrotor."
                             "FlightConfig or None")
        if self.n_drones > MAX_DRONES:
            raise ValueError(f"{owner}.n_drones = {self.n_drones!r} is invalid with backend='mujoco': it must be "
                             f"an integer in [2, {MAX_DRONES}]")
        try:
            replace(flight or FlightConfig(), n_drones=int(self.n_drones), control_dt=float(self.control_dt))
        except ValueError as err:  # the control period is no multiple of the physics step, or too many of them
            raise ValueError(f"{owner}.control_rate_hz = {self.control_rate_hz!r} is invalid with this flight "
                             f"config: {err}") from None

    def _check_failures(self, owner: str) -> None:
        failures = self.failures
        if failures is None:
            return
        if not isinstance(failures, (FailureSchedule, RandomFailures)):
            raise ValueError(f"{owner}.failures = {failures!r} is invalid: it must be a FailureSchedule, a "
                             "RandomFailures or None")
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
    def spec(self) -> SwarmSpec:
        """The swarm constants of this env (r_s, m, a_max from the config; r_b the paper's): what its scripted
        policies are built with (:func:`herdsim.controllers.policies.scripted_policy`)."""
        return SwarmSpec(r_b=PAPER.r_b, r_s=self.sensing_range, n_sectors=self.n_sectors, a_max=self.max_acceleration)

    @property
    def control_dt(self) -> float:
        """Seconds per control step."""
        return 1.0 / self.control_rate_hz

    @property
    def episode_length(self) -> float:
        """Episode length in s: ``episode_seconds``, or the task's default when it is None."""
        if self.episode_seconds is not None:
            return self.episode_seconds
        return self.task_object.default_seconds(self.n_drones, self.backend, self.altitude)

    @property
    def negotiation_params(self) -> NegotiationParams:
        """``negotiation``, or Table 1 gains with ``stable_substeps`` sub-steps when it is None."""
        if self.negotiation is not None:
            return self.negotiation
        base = NegotiationParams()
        return replace(base, substeps=stable_substeps(self.n_drones, self.control_dt, base))


def _check_int(owner: str, name: str, value: object, low: int, high: int | None = None) -> None:
    if (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low
            or (high is not None and value > high)):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be an integer {allowed}")


def check_seed(name: str, seed: object) -> int:
    """``seed`` as an int; ``ValueError`` naming ``name`` unless it is an integer >= 0 (never a bool)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} = {seed!r} is invalid: it must be an integer >= 0 (or None for fresh entropy)")
    return int(seed)


def ring_size_range(r_inner: float, r_outer: float, min_spacing: float, r_s: float) -> tuple[int, int]:
    """``(low, high)`` swarm sizes for which the annulus layout (``scenarios.annulus``) is drawn connected.

    ``high`` is the layout's own packing limit (0.9 of random jamming). ``low`` is calibrated: with
    ``n >= 3.5 · area / r_s² + 5`` at least 65 % of single draws were connected over 40 seeds at r_s = 8.4,
    12, 20, 40 and 100 m in the 18-28 m ring, so the layout's 20 attempts all fail with probability < 1e-9.
    """
    area = math.pi * (r_outer**2 - r_inner**2)
    disc = math.pi * (min_spacing / 2.0) ** 2
    high = math.floor(0.9 * RSA_JAMMING_COVERAGE * area / disc) if min_spacing else LIMITS["n_drones"][1]
    low = max(2, math.ceil(3.5 * area / r_s**2) + 5)
    return low, high


__all__ = ["BACKENDS", "STATE_PER_DRONE", "TIME_LIMIT", "SwarmEnvConfig", "check_seed"]
