"""The paper's flight study (§5.3, Fig. 5) in MuJoCo: take-off in batches, climb, aggregate, track.

The swarm law of :mod:`herdsim.controllers` (the same code as on point masses) acts on the drones'
horizontal positions and velocities in paper units (scale s = 1 for the ~1.3 kg quadrotor, SPEC §9.4);
its accelerations go through the converter and attitude control of
:class:`herdsim.envs.quadrotor.QuadrotorSwarm`, which MuJoCo steps.

Timeline of the ``mission`` flight (all times configurable):

    0 … climb_end          batches of drones take off every ``batch_interval`` s and climb to
                           ``altitude`` at ``climb_speed``; horizontally they hold their take-off spot
    climb_end …            the swarm law runs (the shepherding scheme first negotiates with the drones
                           held, its initialisation phase)
    track_start …          the virtual centre's reference moves at ``reference_speed`` towards a target
                           ``track_distance`` m away; 1/5 of the drones are informed

The ``aggregate`` flight starts with the swarm already hovering at altitude and only aggregates.

Robustness (all optional, :class:`MissionConfig`): ``faults`` — a drone failing at ``t_f`` has its motors
cut (it falls) and leaves the swarm law, which the survivors go on negotiating (``retain``), plus the
network and sensing models of :mod:`herdsim.envs.faults`; ``wind`` — constant wind and gusts as drag forces
(:mod:`herdsim.envs.disturbances`); ``vehicles`` — per-drone mass, inertia and motor randomisation. Metrics,
collisions and the crash count cover the drones that have not failed; ``failed`` counts the others.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np

from herdsim.controllers.base import PAPER, SwarmController, SwarmState, check_choice, check_range
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.negotiation import NegotiationParams, stable_substeps
from herdsim.controllers.registry import CONTROLLERS, make_controller
from herdsim.controllers.sensing import SensingParams
from herdsim.controllers.shepherding import ShepherdingController, ShepherdingParams
from herdsim.envs import metrics
from herdsim.envs.disturbances import VehicleRandomization, WindConfig, WindField, apply_vehicles
from herdsim.envs.faults import FailureEvent, FailureSchedule, FaultConfig
from herdsim.envs.quadrotor import FlightConfig, QuadrotorSwarm
from herdsim.envs.scenarios import Delayed, ToTarget, attachment_cloud, informed_mask

FLIGHTS = ("mission", "aggregate")
COLLISION_MARGIN = 0.5
"""m: two drones close by at most this much in one control step (2 × 10 m/s × 0.02 s, rounded up)."""


@dataclass(frozen=True)
class MissionConfig:
    """One flight of the MuJoCo swarm."""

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
    """Vertical speed of the climb, m/s."""
    batches: int = 5
    """Take-off batches (paper: 'take off in batches')."""
    batch_interval: float = 1.5
    """Seconds between two batches' take-off."""
    settle_seconds: float = 3.0
    """Hover time after the last drone reaches altitude, before the swarm law starts."""
    aggregate_seconds: float = 35.0
    """Aggregation time before the reference starts to move (mission flight), s."""
    reference_speed: float = 2.0
    """Speed of the moving reference, m/s (paper: 2 m/s)."""
    track_distance: float = 120.0
    """Distance from the aggregated centre to the target, m (along +x)."""
    informed_fraction: float = 0.2
    """Fraction of drones that know the reference (paper: 1/5)."""
    start_spacing: float = 6.0
    """Attachment spacing of the random connected start positions, m (SPEC §8)."""
    max_acceleration: float = 4.0
    """Saturation of the swarm law's horizontal acceleration, m/s² (SPEC §4.4, ~g·tan 22°)."""
    role_hold: float = 0.0
    """Shepherding only: role hysteresis, s (``ShepherdingParams.role_hold``; 0: the paper's law)."""
    collision_distance: float = 0.7
    """Two drones closer than this (centre to centre, m) count as a collision: the frame's span."""
    seed: int = 0
    """Seed of the start positions and the informed drones."""
    record_every: float = 0.1
    """Metrics and trajectory sampling period, s."""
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
        check_range(owner, "start_spacing", self.start_spacing, 0.0, 8.4, low_open=True)
        check_range(owner, "max_acceleration", self.max_acceleration, 0.0, low_open=True)
        check_range(owner, "role_hold", self.role_hold, 0.0)
        check_range(owner, "collision_distance", self.collision_distance, 0.0, low_open=True)
        check_range(owner, "record_every", self.record_every, 0.0, low_open=True)
        for name, kind in (("physics", FlightConfig), ("faults", FaultConfig), ("wind", WindConfig),
                           ("vehicles", VehicleRandomization)):
            value = getattr(self, name)
            if not (isinstance(value, kind) or (value is None and name != "physics")):
                raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be a {kind.__name__}"
                                 + ("" if name == "physics" else " or None"))

    @property
    def climb_end(self) -> float:
        """When the swarm law starts, s."""
        if self.flight == "aggregate":
            return 0.0
        return (self.batches - 1) * self.batch_interval + self.altitude / self.climb_speed + self.settle_seconds

    @property
    def track_start(self) -> float:
        """When the reference starts to move, s (inf for the aggregate flight)."""
        return self.climb_end + self.aggregate_seconds if self.flight == "mission" else float("inf")

    def phase(self, t: float) -> str:
        """'climb', 'aggregate' or 'track' at time ``t``."""
        if t < self.climb_end:
            return "climb"
        return "aggregate" if t < self.track_start else "track"


def flight_controller(config: MissionConfig) -> SwarmController:
    """The swarm law for drones: saturated, and for the shepherding scheme with its initialisation phase."""
    if config.controller == "shepherding":
        negotiation = NegotiationParams(init_time=30.0, init_tolerance=0.05)
        substeps = stable_substeps(config.n_drones, config.physics.control_dt, negotiation)
        return ShepherdingController(ShepherdingParams(max_acceleration=config.max_acceleration,
                                                       role_hold=config.role_hold),
                                     replace(negotiation, substeps=substeps))
    controller = make_controller(config.controller)
    params = getattr(controller, "params", None)
    if params is not None and hasattr(params, "max_acceleration"):
        controller.params = replace(params, max_acceleration=config.max_acceleration)
    return controller


def climb_altitude_reference(config: MissionConfig, t: float, batch: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """``(n,)`` altitude set-points during take-off: each batch ramps from the ground at ``climb_speed``."""
    started = np.maximum(t - batch * config.batch_interval, 0.0)
    return np.minimum(ground + config.climb_speed * started, config.altitude)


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
    """Runs one :class:`MissionConfig` flight.

    ``run(on_step=...)`` calls ``on_step(mission)`` after every control step (the video writer uses it to
    grab frames); ``on_record(row)`` receives every metrics row as it is produced.
    """

    def __init__(self, config: MissionConfig) -> None:
        self.config = config
        n = config.n_drones
        self.swarm = QuadrotorSwarm(replace(config.physics, n_drones=n))
        self.controller = flight_controller(config)
        self.rng = np.random.default_rng(config.seed)
        self.time = 0.0
        self.reference = None
        self.informed = None
        self.alive = np.ones(n, dtype=bool)
        """``(n,)`` bool, drones that have not failed (the swarm law and the metrics see only these)."""
        self._start_xy = attachment_cloud(n, config.start_spacing, self.rng)
        self._batch = np.arange(n) * config.batches // n
        self.rng.shuffle(self._batch)
        self._ground = None
        self._law_on = False
        self._fail_time = None
        if config.faults is not None:
            fault_rng = config.faults.rng()
            self._fail_time = config.faults.schedule(n, fault_rng).failure_times(n)
            if np.count_nonzero(np.isfinite(self._fail_time)) > n - 2:
                raise ValueError(f"MissionConfig.faults: the failure schedule leaves fewer than 2 of {n} drones")
            config.faults.equip(self.controller, fault_rng)
        if config.vehicles is not None:
            apply_vehicles(self.swarm, config.vehicles.sample(n, config.vehicles.rng()))
        self.wind = None if config.wind is None else WindField(config.wind, n, self.swarm.control_dt)

    # --- episode ---------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Drones at rest on the ground (mission) or hovering at altitude (aggregate)."""
        cfg = self.config
        airborne = cfg.flight == "aggregate"
        z = np.full(cfg.n_drones, cfg.altitude if airborne else 0.0)
        self.swarm.reset(np.column_stack([self._start_xy, z]), airborne=airborne)
        self._ground = self.swarm.positions()[:, 2].copy()
        self.time = 0.0
        self.reference, self.informed = None, None
        self.alive[:] = True
        self._law_on = False
        if self.wind is not None:
            self.wind.reset(cfg.wind.rng())
            self.swarm.external_force = self.wind.force(self.swarm.velocities())
        self._apply_failures()
        if airborne:
            self._start_swarm_law()

    def _horizontal_state(self) -> SwarmState:
        """Planar state of the drones that have not failed."""
        p, v = self.swarm.positions(), self.swarm.velocities()
        alive = self.alive
        return SwarmState(p[alive, :2], v[alive, :2], self.time)

    def _start_swarm_law(self) -> None:
        state = self._horizontal_state()
        self.controller.reset(state)
        if hasattr(self.controller, "initialise"):
            self.controller.initialise(state, self.swarm.control_dt)
        self._law_on = True

    def _apply_failures(self) -> None:
        """Drones due to fail by now: motors cut, out of the swarm law from the next control step on."""
        if self._fail_time is None:
            return
        failing = self.alive & (self._fail_time <= self.time + 1e-9)
        if not failing.any():
            return
        self.swarm.disable(failing)
        if self._law_on and hasattr(self.controller, "retain"):
            self.controller.retain(~failing[self.alive])
        self.alive &= ~failing

    def _start_tracking(self) -> None:
        cfg = self.config
        centre = getattr(self.controller, "centre", None)
        start = centre.p_hat.mean(axis=0) if centre is not None else self._horizontal_state().positions.mean(0)
        self.reference = Delayed(ToTarget(start, start + np.array([cfg.track_distance, 0.0]),
                                          cfg.reference_speed), self.time)
        n_alive = int(self.alive.sum())
        k = max(1, round(cfg.informed_fraction * n_alive))
        self.informed = informed_mask(k, n_alive, has_reference=True, rng=self.rng)
        negotiator = getattr(self.controller, "negotiator", None)
        if negotiator is not None:
            negotiator.set_reference(self.reference, self.informed)
        else:
            self.controller.reset(self._horizontal_state(), informed=self.informed, reference=self.reference)

    def step(self) -> None:
        """One control step: the swarm law (or the take-off hold) then the flight stack's physics steps."""
        cfg = self.config
        phase_before = cfg.phase(self.time)
        if phase_before == "climb":
            p, v = self.swarm.positions(), self.swarm.velocities()
            acc = 1.0 * (self._start_xy - p[:, :2]) - 2.0 * v[:, :2]  # hold the take-off spot
            z_ref = climb_altitude_reference(cfg, self.time, self._batch, self._ground)
        else:
            acc = np.zeros((cfg.n_drones, 2))
            acc[self.alive] = self.controller(self._horizontal_state(), self.swarm.control_dt)
            z_ref = np.full(cfg.n_drones, cfg.altitude)
        self.swarm.step_acceleration(acc, z_ref)
        self.time += self.swarm.control_dt
        if self.wind is not None:  # the drag force of the next step: wind and drone velocity now
            self.wind.step()
            self.swarm.external_force = self.wind.force(self.swarm.velocities())
        self._apply_failures()
        phase_after = cfg.phase(self.time)
        if phase_before == "climb" and phase_after != "climb":
            self._start_swarm_law()
        if phase_after == "track" and self.reference is None:
            self._start_tracking()

    # --- measurement -----------------------------------------------------------------------------------
    def record(self) -> dict:
        """Scalar metrics now (horizontal swarm metrics in paper units + altitude and safety)."""
        cfg = self.config
        p, v = self.swarm.positions()[self.alive], self.swarm.velocities()[self.alive]
        centre = getattr(self.controller, "centre", None)
        herding = getattr(self.controller, "herding", None)
        law_on = cfg.phase(self.time) != "climb"
        p_ref = v_ref = None
        if self.reference is not None:
            s = self.reference(self.time)
            p_ref, v_ref = s.position, s.velocity
        elif centre is not None and law_on:
            p_ref, v_ref = centre.p_hat.mean(axis=0), np.zeros(2)
        row = {"time": self.time, "phase": cfg.phase(self.time)}
        row.update(metrics.snapshot(
            p[:, :2], v[:, :2], PAPER.r_s, herding=herding if law_on else None,
            p_hat=centre.p_hat if (centre is not None and law_on) else None,
            v_hat=centre.v_hat if (centre is not None and law_on) else None, p_ref=p_ref, v_ref=v_ref,
        ))
        row.update(
            altitude_mean=float(p[:, 2].mean()), altitude_min=float(p[:, 2].min()),
            altitude_max=float(p[:, 2].max()), min_distance_3d=metrics.min_pairwise_distance(p),
            tracking_error=float(np.linalg.norm(p[:, :2].mean(0) - p_ref)) if self.reference is not None
            else float("nan"),
            crashed=int((self.crashed() & self.alive).sum()),
        )
        if self._fail_time is not None:
            row["failed"] = int((~self.alive).sum())
        return row

    def collisions(self) -> np.ndarray:
        """``(k, 2)`` pairs of drones that have not failed closer than the collision distance (3-D), i < j.

        Uses the swarm law's own neighbour search when it has one: its planar distances, from the start of
        the control step, pick candidates within a margin of what a drone can move in one step; candidates
        are then checked in 3-D. A fresh k-d tree query otherwise.
        """
        index = np.flatnonzero(self.alive)
        p = self.swarm.positions()[index]
        graph = getattr(self.controller, "graph", None)
        if graph is None or graph.n != len(p):
            return index[metrics.collision_pairs(p, self.config.collision_distance)]
        close = (graph.distance < self.config.collision_distance + COLLISION_MARGIN) & (graph.i < graph.j)
        i, j = graph.i[close], graph.j[close]
        hit = np.linalg.norm(p[i] - p[j], axis=1) < self.config.collision_distance
        return np.column_stack([index[i[hit]], index[j[hit]]])

    def crashed(self) -> np.ndarray:
        """``(n,)`` drones that fell: below half the altitude once the climb is over, or flipped (failed
        drones included: they fall by design)."""
        if self.config.phase(self.time) == "climb":
            return np.zeros(self.config.n_drones, dtype=bool)
        upright = self.swarm.rotation_matrices()[:, 2, 2]
        return (self.swarm.positions()[:, 2] < 0.5 * self.config.altitude) | (upright < 0.0)

    def run(
        self,
        progress: Callable[[int, int], None] | None = None,
        on_step: Callable[[FlightMission], None] | None = None,
        on_record: Callable[[dict], None] | None = None,
    ) -> FlightLog:
        """Fly the whole mission; returns the log (metrics, sampled positions, collisions, summary)."""
        cfg = self.config
        self.reset()
        dt = self.swarm.control_dt
        total = round(cfg.seconds / dt)
        stride = max(1, round(cfg.record_every / dt))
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
            self.step()
            sim_wall += time.perf_counter() - start
            if cfg.phase(self.time) != "climb":
                for i, j in map(tuple, self.collisions()):
                    if (i, j) not in seen:
                        seen.add((i, j))
                        log.collisions.append({"time": self.time, "pair": [int(i), int(j)]})
            if k % stride == 0 or k == total:
                sample()
            if on_step is not None:
                on_step(self)
            if progress is not None:
                progress(k, total)
        log.summary = summarise(cfg, log, sim_wall)
        return log


def summarise(config: MissionConfig, log: FlightLog, sim_wall: float) -> dict:
    """The numbers a user checks after a flight (the issue's acceptance criteria among them)."""
    t = np.array(log.times)
    alt = np.array([r["altitude_min"] for r in log.rows]), np.array([r["altitude_max"] for r in log.rows])
    law_on = t >= config.climb_end
    arrival = config.track_start + config.track_distance / config.reference_speed
    tracking = (t >= config.track_start + 15.0) & (t < arrival)  # steady: 15 s after the reference starts
    summary = {
        "controller": CONTROLLERS[config.controller].label,
        "flight": config.flight,
        "n_drones": config.n_drones,
        "seconds": config.seconds,
        "real_time_factor": config.seconds / sim_wall if sim_wall > 0 else float("nan"),
        "climb_end_s": config.climb_end,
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
