"""The paper's flight study (§5.3, Fig. 5) in MuJoCo: take-off in batches, climb, aggregate, track.

A flight is one episode of the batched core (:class:`herdsim.envs.core.SingleWorldCore`) on the MuJoCo
backend: :class:`MissionConfig` holds the user's options and maps them onto a
:class:`~herdsim.envs.swarm_env.SwarmEnvConfig` (:meth:`MissionConfig.env_config`) whose task is
:class:`~herdsim.envs.benchmark.tasks.MissionTask` (``flight='mission'``) or
:class:`~herdsim.envs.benchmark.tasks.AggregateTask` (``flight='aggregate'``). The timeline lives in the task;
:class:`FlightMission` only feeds the scripted policy's actions to the core and records what the core holds.

The swarm law flies as its scripted policy (:mod:`herdsim.controllers.policies`): the shepherding scheme as
:class:`~herdsim.controllers.policies.ShepherdingPolicy` on the drones' observations (the negotiation runs
in the core, each drone's radio), the baselines as state-based policies reading ``core.view()``. Their
horizontal accelerations go through the converter and attitude control of
:class:`herdsim.envs.physics.quadrotor.QuadrotorSwarm`, which MuJoCo steps.

Timeline of the ``mission`` flight (:class:`~herdsim.envs.benchmark.tasks.MissionTask`, all times configurable):

    reset                  negotiation first (SPEC §2.3 rule 4): the drones, on the ground, negotiate the
                           virtual centre until every estimate agrees within ``init_tolerance`` (at most
                           ``init_max_seconds``); how long it ran is in the summary (``negotiation_init_s``)
    0 … climb_end          batches of drones take off every ``batch_interval`` s and climb to ``altitude``
                           at ``climb_speed``, then hover ``settle_seconds``; horizontally they hold their
                           take-off spot (``MissionTask.gate = 'climbed'``)
    climb_end …            the swarm law acts; the reference rests at the start centroid
    track_start …          the reference moves at ``reference_speed`` towards a target ``track_distance`` m
                           away along +x; 1/5 of the drones (``informed_fraction``) know it

The ``aggregate`` flight starts with the swarm already hovering at altitude and only aggregates.

Start positions: random and connected (``start_spacing``, drawn from ``seed``), or a user's
(``positions``, :func:`herdsim.envs.benchmark.layouts.load_positions`; ``herdsim fly --positions FILE``), which become
``SwarmEnvConfig.positions``.

Robustness (all optional) maps onto the core's one robustness config: ``faults`` (failures, ``comms``,
``sensing``) → ``SwarmEnvConfig.failures/comms/sensing``, ``wind`` and ``vehicles`` → the same fields. A drone
failing at ``t_f`` has its motors cut (it falls) and leaves the negotiation, which the survivors go on.
Random draws (failing drones, packet fates, noise, gusts, vehicles) come from the episode's generator
(seeded by ``seed``, the flight's only seed). Metrics, collisions and the crash count cover the drones that
have not failed; ``failed`` counts the others.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np

from herdsim.controllers.base import PAPER, check_choice, check_range
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.graph_kernels import close_pairs
from herdsim.controllers.negotiation import MAX_INIT_TIME, NegotiationParams, VirtualCentre, stable_substeps
from herdsim.controllers.policies import ControllerPolicy, Policy, ShepherdingPolicy, reads_view
from herdsim.controllers.registry import CONTROLLERS, make_controller
from herdsim.controllers.sensing import SensingParams
from herdsim.controllers.shepherding import ShepherdingParams
from herdsim.envs.benchmark import metrics
from herdsim.envs.benchmark.faults import FailureEvent, FailureSchedule, FaultConfig
from herdsim.envs.benchmark.layouts import as_positions, check_spacing
from herdsim.envs.benchmark.scenarios import attachment_cloud
from herdsim.envs.benchmark.tasks import AggregateTask, MissionTask, Task, TerminationParams
from herdsim.envs.core import SingleWorldCore, WorldStep
from herdsim.envs.physics.disturbances import VehicleRandomization, WindConfig
from herdsim.envs.physics.quadrotor import FlightConfig, SimulationUnstable
from herdsim.envs.swarm_env import MAX_INIT_SUBSTEPS, TIME_LIMIT, SwarmEnvConfig

FLIGHTS = ("mission", "aggregate")
ARENA_MARGIN = 1000.0
"""m: drones farther than the track distance plus this from the origin leave the flight (out of the arena)."""


@dataclass(frozen=True)
class MissionConfig:
    """One flight of the MuJoCo swarm: the user's options (see :meth:`env_config` for where each goes)."""

    n_drones: int = 50
    """Number of quadrotors."""
    controller: str = "shepherding"
    """Swarm law by registry name (``herdsim list controllers``)."""
    flight: str = "mission"
    """'mission' (take-off, climb, aggregate, track) or 'aggregate' (start hovering, aggregate only)."""
    seconds: float = 120.0
    """Flight duration, s."""
    altitude: float = 20.0
    """Flight altitude above the ground, m (paper: 20 m)."""
    climb_speed: float = 3.0
    """Vertical speed of the climb, m/s (``MissionTask.climb_rate``)."""
    batches: int = 5
    """Take-off batches (paper: 'take off in batches') of ``ceil(n_drones / batches)`` drones
    (``MissionTask.batch_size``)."""
    batch_interval: float = 1.5
    """Seconds between two batches' take-off."""
    settle_seconds: float = 3.0
    """Hover time after the last drone reaches altitude, before the swarm law starts."""
    aggregate_seconds: float = 35.0
    """Aggregation time before the reference starts to move (mission flight), s."""
    reference_speed: float = 2.0
    """Speed of the moving reference, m/s (paper: 2 m/s)."""
    track_distance: float = 120.0
    """Distance from the start centroid to the target, m (along +x)."""
    informed_fraction: float = 0.2
    """Fraction of drones that know the reference (paper: 1/5)."""
    start_spacing: float = 6.0
    """Attachment spacing of the random connected start positions, m (SPEC §8; unused with ``positions``)."""
    max_acceleration: float = PAPER.a_max
    """Saturation of the swarm law's horizontal acceleration, m/s² (SPEC §4.4, ~g·tan 22°)."""
    role_hold: float = 0.0
    """Shepherding only: role hysteresis, s (``ShepherdingParams.role_hold``; 0: the paper's law)."""
    collision_distance: float = 0.7
    """Two drones closer than this (centre to centre, m) count as a collision: the frame's span."""
    seed: int = 0
    """Seed of the flight's generator: start positions, informed drones and every random fault."""
    record_every: float = 0.1
    """Metrics and trajectory sampling period, s."""
    init_max_seconds: float = MAX_INIT_TIME
    """Cap of the negotiation-first phase, s (default 600; it stops earlier once the estimates agree; at most
    the time that fits ``swarm_env.MAX_INIT_SUBSTEPS`` negotiation sub-steps); 0: no such phase (the baselines,
    which have no negotiation, never have one)."""
    init_tolerance: float = 0.05
    """The negotiation-first phase ends once every drone's centre estimate is within this of every other, m."""
    positions: object = None
    """A user's start layout, ``(n_drones, 2)`` or ``(n_drones, 3)`` m (None: random, ``start_spacing``);
    stored as a tuple of rows."""
    physics: FlightConfig = field(default_factory=FlightConfig)
    """Quadrotor physics and low-level control (its n_drones is overridden by ``n_drones``)."""
    faults: FaultConfig | None = None
    """Drone failures (motors cut: the drone falls), network and sensing faults (None: none)."""
    wind: WindConfig | None = None
    """Constant wind and gusts (None: still air)."""
    vehicles: VehicleRandomization | None = None
    """Per-drone randomisation of mass, inertia and motors (None: identical nominal drones)."""

    def __post_init__(self) -> None:
        owner = "MissionConfig"
        for name in ("n_drones", "batches", "seed"):  # whole numbers (not 1.5, not True)
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be a whole number")
        check_range(owner, "seed", self.seed, 0)
        check_range(owner, "n_drones", self.n_drones, 2)
        check_choice(owner, "controller", self.controller, tuple(CONTROLLERS))
        check_choice(owner, "flight", self.flight, FLIGHTS)
        check_range(owner, "seconds", self.seconds, 0.0, low_open=True)
        check_range(owner, "altitude", self.altitude, 1.0)
        check_range(owner, "climb_speed", self.climb_speed, 0.0, low_open=True)
        check_range(owner, "batches", self.batches, 1)
        for name in ("batch_interval", "settle_seconds", "aggregate_seconds"):
            check_range(owner, name, getattr(self, name), 0.0)
        check_range(owner, "reference_speed", self.reference_speed, 0.0, low_open=True)
        check_range(owner, "track_distance", self.track_distance, 0.0, low_open=True)
        check_range(owner, "informed_fraction", self.informed_fraction, 0.0, 1.0, low_open=True)
        check_range(owner, "start_spacing", self.start_spacing, 0.0, PAPER.r_s, low_open=True)
        check_range(owner, "max_acceleration", self.max_acceleration, 0.0, low_open=True)
        check_range(owner, "role_hold", self.role_hold, 0.0)
        check_range(owner, "collision_distance", self.collision_distance, 0.0, low_open=True)
        check_range(owner, "record_every", self.record_every, 0.0, low_open=True)
        check_range(owner, "init_max_seconds", self.init_max_seconds, 0.0, MAX_INIT_TIME)
        check_range(owner, "init_tolerance", self.init_tolerance, 0.0, low_open=True)
        for name, kind in (("physics", FlightConfig), ("faults", FaultConfig), ("wind", WindConfig),
                           ("vehicles", VehicleRandomization)):
            value = getattr(self, name)
            if not (isinstance(value, kind) or (value is None and name != "physics")):
                raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be a {kind.__name__}"
                                 + ("" if name == "physics" else " or None"))
        if self.faults is not None:
            try:
                failing = self.faults.failure_spec.count(self.n_drones)
            except ValueError as err:  # an index beyond the swarm
                raise ValueError(f"{owner}.faults.failures: {err}") from None
            if failing > self.n_drones - 2:
                raise ValueError(f"{owner}.faults: the failure schedule leaves fewer than 2 of {self.n_drones} drones")
        if self.positions is not None:
            positions = as_positions(self.positions, self.n_drones, f"{owner}.positions")
            check_spacing(positions, self.collision_distance, f"{owner}.positions", "collision_distance")
            object.__setattr__(self, "positions", tuple(tuple(row) for row in positions.tolist()))

    # --- the mapping onto the core ---------------------------------------------------------------------
    def task(self) -> Task:
        """The core's task with this flight's timeline."""
        if self.flight == "aggregate":
            return AggregateTask()
        return MissionTask(
            speed=self.reference_speed, informed_fraction=self.informed_fraction,
            aggregate_seconds=self.aggregate_seconds, target_offset=(float(self.track_distance), 0.0),
            batch_size=-(-self.n_drones // self.batches), batch_interval=self.batch_interval,
            climb_rate=self.climb_speed, settle_seconds=self.settle_seconds, gate="climbed",
        )

    def negotiation(self) -> NegotiationParams:
        """The onboard negotiation: Table 1 gains, stable sub-steps, the negotiation-first phase's cap."""
        base = NegotiationParams(init_tolerance=self.init_tolerance)
        substeps = stable_substeps(self.n_drones, self.physics.control_dt, base)
        fits = (MAX_INIT_SUBSTEPS // substeps - 1) * self.physics.control_dt  # the most the env accepts
        cap = min(self.init_max_seconds, fits) if self.controller == "shepherding" else 0.0
        return replace(base, substeps=substeps, init_time=cap)

    def start_layout(self, rng: np.random.Generator) -> np.ndarray:
        """``(n, 2)`` start positions: ``positions``, or a random connected cloud drawn from ``rng``."""
        if self.positions is not None:
            return np.array(self.positions, dtype=float)[:, :2]
        return attachment_cloud(self.n_drones, self.start_spacing, rng, r_s=PAPER.r_s)

    def env_config(self, layout: np.ndarray) -> SwarmEnvConfig:
        """The core's configuration of this flight, starting at ``layout`` (``(n, 2)`` m)."""
        robustness = (self.faults or FaultConfig()).env_fields()  # failures, comms, sensing (None where ideal)
        return SwarmEnvConfig(
            backend="mujoco", n_drones=self.n_drones, task=self.flight, task_params=self.task(),
            control_rate_hz=1.0 / self.physics.control_dt, episode_seconds=self.seconds,
            max_acceleration=self.max_acceleration, altitude=self.altitude, negotiation=self.negotiation(),
            # collisions are events of the flight (counted, the drones fly on); crashes end a drone
            termination=TerminationParams(collision_distance=0.0, arena_radius=self.track_distance + ARENA_MARGIN,
                                          ceiling=max(100.0, 5.0 * self.altitude)),
            flight=self.physics, positions=layout, wind=self.wind, vehicles=self.vehicles, **robustness,
        )


def flight_policy(config: MissionConfig, env: SwarmEnvConfig) -> Policy:
    """The scripted policy of ``config.controller``, saturated at ``max_acceleration``, with the env's r_s and m:
    the shepherding scheme on the observations, the baselines on ``core.view()``."""
    spec = env.spec
    if config.controller == "shepherding":
        return ShepherdingPolicy(ShepherdingParams(r_b=spec.r_b, r_s=spec.r_s, n_sectors=spec.n_sectors,
                                                   max_acceleration=config.max_acceleration,
                                                   role_hold=config.role_hold))
    controller = make_controller(config.controller)
    params = getattr(controller, "params", None)
    if params is not None and hasattr(params, "max_acceleration"):
        controller.params = replace(params, max_acceleration=config.max_acceleration)
    return ControllerPolicy(controller)


@dataclass
class FlightLog:
    """What a flight recorded: metric series, sampled positions, collision events, a summary."""

    times: list[float] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    collisions: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)

    def series(self, key: str) -> np.ndarray:
        return np.array([r[key] for r in self.rows], dtype=float)


class FlightMission:
    """One :class:`MissionConfig` flight on the core: the policy's actions in, the core's state recorded.

    ``run(on_step=...)`` calls ``on_step(mission)`` after every control step (the video writer uses it to
    grab frames); ``on_record(row)`` receives every metrics row as it is produced. ``reset()``, ``step()``,
    ``record()`` and ``collisions()`` are the same pieces for callers with their own schedule (the soak test).
    """

    def __init__(self, config: MissionConfig) -> None:
        self.config = config
        rng = np.random.default_rng(config.seed)  # the flight's one generator: the layout first, then the core
        layout = config.start_layout(rng)
        self._rng = rng
        self.env_config = config.env_config(layout)
        self.core = SingleWorldCore(self.env_config)
        self.swarm = self.core.backend.swarm
        """The :class:`~herdsim.envs.physics.quadrotor.QuadrotorSwarm` the core's backend steps (model, data, state)."""
        self.task = self.core.task
        ground = self.core.ground if config.flight == "mission" else None
        n = config.n_drones
        self.climb_end = self.task.law_start(n, config.altitude, ground) if config.flight == "mission" else 0.0
        """When the swarm law starts, s (the task's :meth:`~herdsim.envs.benchmark.tasks.MissionTask.law_start`)."""
        self.track_start = (self.task.track_start(n, config.altitude, ground) if config.flight == "mission"
                            else float("inf"))
        """When the reference starts to move, s (inf for the aggregate flight)."""
        self.policy = flight_policy(config, self.env_config)
        self._reads_view = reads_view(self.policy)
        self.obs: np.ndarray | None = None
        self._lost = np.zeros(n, dtype=bool)

    # --- episode ---------------------------------------------------------------------------------------
    def phase(self, t: float) -> str:
        """'climb', 'aggregate' or 'track' at time ``t``."""
        if t < self.climb_end - 1e-9:
            return "climb"
        return "aggregate" if t < self.track_start - 1e-9 else "track"

    @property
    def time(self) -> float:
        return self.core.time

    @property
    def alive(self) -> np.ndarray:
        """``(n,)`` bool, drones still flying in the swarm (not failed, not crashed; a view)."""
        return self.core.alive

    @property
    def centre(self) -> VirtualCentre:
        """The negotiated virtual centre of the drones still in the swarm (``(k, 2)`` estimates)."""
        c, live = self.core.negotiator.centre, self.core.alive
        return VirtualCentre(c.p_hat[live].copy(), c.v_hat[live].copy(), c.a_hat[live].copy())

    @property
    def init_seconds(self) -> float:
        """How long the negotiation-first phase of the last reset ran, s."""
        return self.core.init_seconds

    def reset(self) -> None:
        """Drones at rest on the ground (mission) or hovering at altitude (aggregate); the negotiation first."""
        self.obs, _ = self.core.reset(copy.deepcopy(self._rng))  # every reset: the same episode
        self.policy.reset(self.core.view())
        self._lost[:] = False

    def step(self) -> WorldStep:
        """One control step: the policy's actions on the observation (and the view), then the core's step.

        Raises:
            SimulationUnstable: MuJoCo diverged (the core ended the episode with the state before the step).
        """
        result = self.core.step(self.policy(self.obs, self.core.view() if self._reads_view else None))
        reason = result.info.get("truncation_reason")
        if reason is not None and reason != TIME_LIMIT:
            raise SimulationUnstable(reason)
        self.obs = result.obs
        for cause in ("crash", "collision", "out_of_arena"):
            self._lost |= result.causes[cause]
        return result

    def _in_swarm(self) -> np.ndarray:
        """``(n,)`` drones in the swarm now: alive, and not due to fail (a failure at t cuts the motors at the
        end of the step that ends at t; a flight counts the drone as failed from t on)."""
        core = self.core
        return core.alive & ~(core.fail_time <= core.time + 1e-9)

    # --- measurement -----------------------------------------------------------------------------------
    def record(self) -> dict:
        """Scalar metrics now (horizontal swarm metrics in paper units + altitude and safety), from the core."""
        cfg, core = self.config, self.core
        t = core.time
        live = self._in_swarm()
        batch = core.batch
        p, v = batch.positions[0][live], batch.velocities[0][live]
        centre = core.negotiator.centre
        p_hat, v_hat = centre.p_hat[live], centre.v_hat[live]
        reference = core.episode.reference
        if reference is not None:
            s = reference(t)
            p_ref, v_ref = np.asarray(s.position, dtype=float), np.asarray(s.velocity, dtype=float)
        else:
            p_ref, v_ref = p_hat.mean(axis=0), np.zeros(2)
        tracking = self.phase(t) == "track"
        row = {"time": t, "phase": self.phase(t)}
        row.update(metrics.snapshot(p[:, :2], v[:, :2], self.env_config.sensing_range, herding=core.herding[live],
                                    p_hat=p_hat, v_hat=v_hat, p_ref=p_ref, v_ref=v_ref))
        row.update(
            altitude_mean=float(p[:, 2].mean()), altitude_min=float(p[:, 2].min()),
            altitude_max=float(p[:, 2].max()), min_distance_3d=metrics.min_pairwise_distance(p),
            tracking_error=float(np.linalg.norm(p[:, :2].mean(0) - p_ref)) if tracking else float("nan"),
            crashed=int(self.crashed().sum()),
        )
        if cfg.faults is not None:
            row["failed"] = int((~live & ~self._lost).sum())
        return row

    def collisions(self) -> np.ndarray:
        """``(k, 2)`` pairs of drones in the swarm closer than the collision distance now (3-D), i < j.

        Candidates come from the core's metric graph of this step (planar distances, a lower bound of the
        3-D ones); a fresh k-d tree query before the first step.
        """
        d = self.config.collision_distance
        inside = self._in_swarm()
        positions = self.core.batch.positions[0]
        ctx = self.core.context
        if ctx is None:
            index = np.flatnonzero(inside)
            return index[metrics.collision_pairs(positions[index], d)]
        graph = ctx.graph
        return close_pairs(graph.i, graph.j, graph.distance, np.ascontiguousarray(positions), inside, float(d))

    def crashed(self) -> np.ndarray:
        """``(n,)`` drones lost to a crash (hit the ground, flipped, out of the arena: the core ended them), or
        still in the swarm but below half the altitude or upside down once the climb is over."""
        live = self._in_swarm()
        if self.phase(self.time) == "climb":
            return self._lost.copy()
        p = self.core.batch.positions[0]
        upright = self.swarm.rotation_matrices()[:, 2, 2]
        return self._lost | (live & ((p[:, 2] < 0.5 * self.config.altitude) | (upright < 0.0)))

    def run(
        self,
        progress: Callable[[int, int], None] | None = None,
        on_step: Callable[[FlightMission], None] | None = None,
        on_record: Callable[[dict], None] | None = None,
    ) -> FlightLog:
        """Fly the whole mission; returns the log (metrics, sampled positions, collisions, summary)."""
        cfg = self.config
        self.reset()
        total = self.core.max_steps
        stride = max(1, round(cfg.record_every / self.core.dt))
        log = FlightLog()
        seen: set[tuple[int, int]] = set()
        sim_wall = 0.0

        def sample() -> None:
            row = self.record()
            log.rows.append(row)
            log.times.append(self.time)
            log.positions.append(self.swarm.positions().copy())
            if on_record is not None:
                on_record(row)

        sample()
        for k in range(1, total + 1):
            start = time.perf_counter()
            result = self.step()
            sim_wall += time.perf_counter() - start
            if self.phase(self.time) != "climb":
                for i, j in map(tuple, self.collisions()):
                    if (i, j) not in seen:
                        seen.add((i, j))
                        log.collisions.append({"time": self.time, "pair": [int(i), int(j)]})
            if k % stride == 0 or k == total or result.ended:
                sample()
            if on_step is not None:
                on_step(self)
            if progress is not None:
                progress(k, total)
            if result.ended:
                break
        log.summary = summarise(self, log, sim_wall)
        return log


def summarise(mission: FlightMission, log: FlightLog, sim_wall: float) -> dict:
    """The numbers a user checks after a flight (the issue's acceptance criteria among them)."""
    config = mission.config
    t = np.array(log.times)
    alt = np.array([r["altitude_min"] for r in log.rows]), np.array([r["altitude_max"] for r in log.rows])
    law_on = t >= mission.climb_end - 1e-9
    arrival = mission.track_start + config.track_distance / config.reference_speed
    tracking = (t >= mission.track_start + 15.0) & (t < arrival)  # steady: 15 s after the reference starts
    init_cap = mission.env_config.negotiation.init_time
    summary = {
        "controller": CONTROLLERS[config.controller].label,
        "flight": config.flight,
        "n_drones": config.n_drones,
        "seconds": config.seconds,
        "real_time_factor": mission.time / sim_wall if sim_wall > 0 else float("nan"),
        "climb_end_s": mission.climb_end,
        "negotiation_init_s": mission.init_seconds,
        "negotiation_init_agreed": bool(init_cap > 0 and mission.init_seconds < init_cap - 1e-9),
        "altitude_min_after_climb": float(alt[0][law_on].min()) if law_on.any() else float("nan"),
        "altitude_max_after_climb": float(alt[1][law_on].max()) if law_on.any() else float("nan"),
        "components_final": int(log.rows[-1]["components"]),
        "components_max_after_climb": int(max(r["components"] for r, on in zip(log.rows, law_on, strict=True)
                                              if on)) if law_on.any() else -1,
        "min_distance_3d_after_climb": float(min(r["min_distance_3d"] for r, on in zip(log.rows, law_on, strict=True)
                                                if on)) if law_on.any() else float("nan"),
        "collisions": len(log.collisions),
        "crashed": int(log.rows[-1]["crashed"]),
        "failed": int(log.rows[-1].get("failed", 0)),
        "m1_final": float(log.rows[-1]["m1"]),
        "m2_final": float(log.rows[-1]["m2"]),
    }
    if tracking.any():
        summary["polarisation_min_tracking"] = float(np.nanmin([r["m3"] for r, on in zip(log.rows, tracking,
                                                                                        strict=True) if on]))
        errors = [r["tracking_error"] for r, on in zip(log.rows, tracking, strict=True) if on]
        summary["tracking_error_mean"] = float(np.mean(errors))
        summary["tracking_error_max"] = float(np.max(errors))
    return summary


# --- configuration files -------------------------------------------------------------------------------
NESTED = {
    MissionConfig: {"physics": FlightConfig, "faults": FaultConfig, "wind": WindConfig,
                    "vehicles": VehicleRandomization},
    FaultConfig: {"comms": CommsParams, "sensing": SensingParams, "failures": FailureSchedule},
}
"""Fields holding another configuration object, built from a nested table."""


def config_from_dict(kind: type, data: object, where: str | None = None) -> object:
    """``kind(**data)`` with nested tables turned into their configuration objects (see :data:`NESTED`).

    ``FailureSchedule`` is written as a list of ``{time, robots}`` tables. Unknown keys and values of the
    wrong type raise ``ValueError`` naming the key (``where`` prefixes it, e.g. ``'MissionConfig.wind'``);
    invalid values raise the configuration's own ``ValueError`` (field, value, what is allowed).
    """
    where = where or kind.__name__
    if kind is FailureSchedule:
        if not isinstance(data, list):
            raise ValueError(f"{where} = {data!r} is invalid: give a list of {{time, robots}} tables")
        return FailureSchedule(tuple(config_from_dict(FailureEvent, e, f"{where}[{k}]") for k, e in enumerate(data)))
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} = {data!r} is invalid: give a table of {kind.__name__} options")
    names = [f.name for f in fields(kind)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ValueError(f"{where}: unknown option(s) {unknown}: valid options are {names}")
    nested = NESTED.get(kind, {})
    values = {key: config_from_dict(nested[key], value, f"{where}.{key}") if key in nested and value is not None
              else value for key, value in data.items()}
    if kind is FailureEvent and "robots" in values:
        values["robots"] = tuple(values["robots"])
    try:
        return kind(**values)
    except TypeError as err:  # a missing required option
        raise ValueError(f"{where}: {err}") from None


def load_mission_config(path: str | os.PathLike) -> MissionConfig:
    """A :class:`MissionConfig` from a TOML file (top-level keys: its fields; tables: ``[physics]``,
    ``[faults]``, ``[faults.comms]``, ``[wind]``, ``[vehicles]``). Errors name the file and the problem."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        raise ValueError("TOML configuration files need Python 3.11 or later (tomllib)") from None
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise FileNotFoundError(f"configuration file {str(path)!r} not found") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"configuration file {str(path)!r} is not valid TOML: {err}") from None
    except UnicodeDecodeError:
        raise ValueError(f"configuration file {str(path)!r} is not a text (UTF-8) TOML file") from None
    try:
        return config_from_dict(MissionConfig, data)
    except ValueError as err:
        raise ValueError(f"configuration file {str(path)!r}: {err}") from None
