"""The paper's numerical study (SPEC §10): a swarm law run on point-mass robots through the one swarm core.

:func:`simulate` runs a law on a :class:`~herdsim.envs.benchmark.scenarios.Scenario` through
:class:`~herdsim.envs.core.SingleWorldCore` and records a :class:`Trajectory` at a chosen stride;
:func:`study_config` is the core's configuration of such a run (the scenario's start, no terminations,
unclipped laws).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from herdsim.controllers.base import SwarmController, check_range
from herdsim.controllers.negotiation import NegotiationParams, Negotiator
from herdsim.controllers.policies import ControllerPolicy, Policy, ShepherdingPolicy
from herdsim.controllers.registry import make_controller
from herdsim.controllers.shepherding import ShepherdingController
from herdsim.envs.benchmark import metrics
from herdsim.envs.benchmark.scenarios import Scenario, StraightThenCircle
from herdsim.envs.io import write_npz
from herdsim.envs.swarm_env import check_seed

if TYPE_CHECKING:
    from herdsim.envs.benchmark.faults import FaultConfig
    from herdsim.envs.swarm_env import SwarmEnvConfig


@dataclass
class Trajectory:
    """A recorded run. Arrays are stacked over T recorded instants.

    Attributes:
        times: ``(T,)`` s.
        positions, velocities: ``(T, n, d)``.
        p_hat, v_hat: ``(T, n, d)`` virtual-centre estimates (None for laws without negotiation).
        herding: ``(T, n)`` bool role flags (None where the law has no roles).
        metrics: name → ``(T,)`` series of :func:`herdsim.envs.benchmark.metrics.snapshot`.
        info: free-form description (scenario, controller, parameters).
        alive: ``(T, n)`` bool, robots not yet failed (None for runs without faults). A failed robot's
            position stays where it failed, its velocity is 0, its p̂ / v̂ are NaN and its role False;
            the metrics cover the alive robots only.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    p_hat: np.ndarray | None
    v_hat: np.ndarray | None
    herding: np.ndarray | None
    metrics: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)
    alive: np.ndarray | None = None

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "times", "positions", "velocities", "p_hat", "v_hat", "herding", "alive",
    )

    def final_metrics(self) -> dict[str, float]:
        """The last recorded value of every metric."""
        return {k: float(v[-1]) for k, v in self.metrics.items()}

    def save(self, path: str | Path) -> None:
        """Write the trajectory to a compressed ``.npz`` atomically."""
        arrays = {k: getattr(self, k) for k in self._ARRAYS if getattr(self, k) is not None}
        arrays.update({f"metric_{k}": v for k, v in self.metrics.items()})
        write_npz(path, info=np.array(json.dumps(self.info)), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save`."""
        with np.load(path) as data:
            fields = {k: data.get(k) for k in cls._ARRAYS}
            series = {k[len("metric_"):]: data[k] for k in data.files if k.startswith("metric_")}
            return cls(**fields, metrics=series, info=json.loads(str(data["info"])))


def centre_target(scenario: Scenario, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the negotiated centre should be at ``t``: the reference, or the initial centroid at rest."""
    if scenario.reference is not None:
        s = scenario.reference(t)
        return s.position, s.velocity
    centroid = scenario.positions.mean(axis=0)
    return centroid, np.zeros_like(centroid)


def study_policy(controller: SwarmController | str, faults: FaultConfig | None = None) -> Policy:
    """The scripted policy that runs ``controller`` (a law or a registry name) in the core, bit for bit.

    The shepherding scheme reads the core's own negotiation, line-of-sight graph and roles
    (``ShepherdingPolicy(from_state=True)``; with noisy sensing, the sensed observation); any other law
    runs on the full state (``ControllerPolicy``, float64). ``ValueError`` for faults a law cannot take
    (a radio or sensing for a law without negotiation or sensing) and for models installed in the
    controller by hand (give them as ``faults``).
    """
    if isinstance(controller, str):
        controller = make_controller(controller)
    fields = {} if faults is None else faults.env_fields()
    name = getattr(controller, "name", type(controller).__name__)
    if isinstance(controller, ShepherdingController):
        if type(controller.negotiator) is not Negotiator or controller.sensing is not None:
            raise ValueError("simulate: the radio and sensing models are the core's: give them as "
                             "faults=FaultConfig(comms=..., sensing=...), not installed in the controller")
        if controller.params.heading != 0.0:
            raise ValueError(f"simulate: ShepherdingParams.heading = {controller.params.heading!r}; the core's "
                             "sectors start at +x (heading 0)")
        return ShepherdingPolicy(controller.params, from_state=fields.get("sensing") is None)
    for key in ("comms", "sensing"):
        if fields.get(key) is not None:
            what = "negotiation protocol" if key == "comms" else "sensing model"
            raise ValueError(f"FaultConfig.{key}: controller {name!r} has no {what}")
    return ControllerPolicy(controller, dtype=np.float64)


def study_config(
    scenario: Scenario, policy: Policy, *, duration: float, dt: float, negotiation: NegotiationParams | None = None,
    initialise: bool = False, faults: FaultConfig | None = None,
) -> SwarmEnvConfig:
    """The core's configuration of a run of ``policy`` on ``scenario`` as the paper's numerical study makes it.

    The scenario's start (``positions``, and for a tracking scenario its ``informed`` mask and its
    straight-then-circle reference as the 'track' task's ``task_params``), ``termination.enabled=False``
    (collisions and spread are metrics there, not episode ends), ``clip_actions=False`` (the laws are
    unsaturated), ``clock='sum'`` (the study's t += dt), the law's r_s and sectors and the ``negotiation``
    gains (shepherding; default Table 1 with 10 sub-steps), and ``faults.env_fields()``.

    Raises:
        ValueError: a start the core cannot take (3-D, moving, another kind of reference), or
            ``initialise=True`` with ``NegotiationParams.init_time = 0`` or for a law without negotiation.
    """
    from herdsim.envs.benchmark.tasks import TerminationParams, TrackTask
    from herdsim.envs.swarm_env import SwarmEnvConfig

    if scenario.dim != 2:
        raise ValueError(f"simulate: scenario {scenario.name!r} is {scenario.dim}-D; the core's point masses are "
                         "planar (give (n, 2) positions)")
    if np.any(scenario.velocities != 0.0):
        raise ValueError(f"simulate: scenario {scenario.name!r} starts moving; the core starts every drone at rest")
    extra: dict = {}
    if scenario.reference is not None:
        ref = scenario.reference
        if not (type(ref) is StraightThenCircle and np.array_equal(ref.start, scenario.positions.mean(axis=0))):
            raise ValueError(f"simulate: scenario {scenario.name!r} has a {type(ref).__name__} reference; the core's "
                             "'track' task follows a StraightThenCircle from the start's centroid")
        extra = {"task": "track", "informed": scenario.informed,
                 "task_params": TrackTask(speed=ref.speed, straight_time=ref.straight_time, radius=ref.radius)}
    negotiation = negotiation or NegotiationParams()
    if isinstance(policy, ShepherdingPolicy):
        extra.update(sensing_range=policy.params.r_s, n_sectors=policy.params.n_sectors)
    elif initialise:
        raise ValueError(f"simulate: initialise=True, but {policy.name!r} has no negotiation to initialise")
    if initialise and negotiation.init_time <= 0.0:
        raise ValueError("simulate: initialise=True needs NegotiationParams.init_time > 0 (the phase's longest "
                         "time); init_time = 0 would run nothing")
    if not initialise:  # the core runs the phase whenever init_time > 0: off unless asked for
        negotiation = replace(negotiation, init_time=0.0)
    return SwarmEnvConfig(
        backend="pointmass", n_drones=scenario.n, positions=scenario.positions, control_rate_hz=1.0 / dt,
        episode_seconds=duration, negotiation=negotiation, termination=TerminationParams(enabled=False),
        clip_actions=False, clock="sum", **({} if faults is None else faults.env_fields()), **extra,
    )


def simulate(
    scenario: Scenario,
    controller: SwarmController | str,
    *,
    duration: float | None = None,
    dt: float = 0.01,
    record_every: int = 10,
    initialise: bool = False,
    progress: Callable[[int, int], None] | None = None,
    faults: FaultConfig | None = None,
    seed: int | None = 0,
) -> Trajectory:
    """Run ``controller`` on ``scenario`` with the point-mass backend, through the one swarm core.

    A thin convenience over :class:`~herdsim.envs.core.SingleWorldCore`: :func:`study_config` configures
    the core, :func:`study_policy` gives the scripted policy, the core steps (its failures, radio, sensing,
    negotiation and clock), and this function records the :class:`Trajectory`. The shepherding scheme and
    the baselines give the numbers of the controllers stepped on point masses, bit for bit.

    Args:
        scenario: initial state (planar, at rest), informed mask and reference (none, or the tracking
            scenario's straight-then-circle from the centroid).
        controller: ``ShepherdingController`` (its params and negotiation gains are used), any stateless law
            with the shared call shape (Olfati-Saber, the [11] reconstruction), or a registry name.
        duration: simulated seconds (default: ``scenario.duration``).
        dt: control and integration step, s, in [0.001, 1] (the core's ``control_rate_hz = 1 / dt``).
        record_every: record every this many steps (and the last one).
        initialise: run the negotiation-first phase before control (the core's option
            ``NegotiationParams.init_time``, which must be > 0: the phase runs until the estimates agree
            within ``init_tolerance`` or ``init_time`` has passed; ``info["init_seconds"]`` says how long).
            ``ValueError`` with ``init_time = 0`` or for a law without negotiation.
        progress: called as ``progress(step, total_steps)`` after each step.
        faults: failures, network and sensing faults (:mod:`herdsim.envs.benchmark.faults`), as the core's robustness
            fields (:meth:`FaultConfig.env_fields`), drawn from the episode's generator. A failed robot is frozen
            and leaves the graphs and the negotiation at the end of the first control step that ends at or
            after its failure time.
        seed: seed of the episode's one generator (integer ≥ 0, or None for fresh entropy), split by the core
            into the failure, radio and sensing streams; the paper's ideal runs draw nothing from it.

    Returns:
        The recorded :class:`Trajectory`.
    """
    from herdsim.envs.core import SingleWorldCore

    check_range("simulate", "record_every", record_every, 1)
    if seed is not None:
        check_seed("simulate(seed)", seed)
    duration = scenario.duration if duration is None else duration
    check_range("simulate", "duration", duration, 0.0, low_open=True)
    if isinstance(controller, str):
        controller = make_controller(controller)
    policy = study_policy(controller, faults)
    gains = controller.negotiator.params if isinstance(controller, ShepherdingController) else None
    config = study_config(scenario, policy, duration=duration, dt=dt, initialise=initialise, faults=faults,
                          negotiation=gains)
    core = SingleWorldCore(config)
    obs, _ = core.reset(np.random.default_rng(seed))
    view = core.view()
    policy.reset(view)
    negotiates = isinstance(policy, ShepherdingPolicy)  # the baselines have no estimates or roles to record
    rows: list[tuple] = []

    def record(centre, herding: np.ndarray) -> None:
        alive = core.alive.copy()
        xy, v = core.batch.positions[0, :, :2].copy(), core.batch.velocities[0, :, :2].copy()
        p_ref, v_ref = centre_target(scenario, core.time)
        p_hat = v_hat = None
        if negotiates:
            p_hat, v_hat = centre.p_hat.copy(), centre.v_hat.copy()
            p_hat[~alive], v_hat[~alive] = np.nan, np.nan
            herding = herding & alive
        snap = metrics.snapshot(
            xy[alive], v[alive], scenario.r_s, herding=herding[alive] if negotiates else None,
            p_hat=None if p_hat is None else p_hat[alive], v_hat=None if v_hat is None else v_hat[alive],
            p_ref=p_ref, v_ref=v_ref,
        )
        if faults is not None:
            snap["alive"] = float(alive.sum())
        rows.append((core.time, xy, v, p_hat, v_hat, herding.copy() if negotiates else None, snap,
                     None if faults is None else alive))

    record(core.batch.start_centre, core.herding.copy())
    total, k = core.max_steps, 0
    while True:  # the estimates and roles the step acts on are those recorded with its end state
        centre, herding = core.negotiator.centre, core.herding.copy()
        result = core.step(policy(obs, view))
        k += 1
        if k % record_every == 0 or result.ended:
            record(centre, herding)
        if progress is not None:
            progress(k, total)
        if result.ended:
            break
        obs, view = result.obs, core.view()
    info = {"scenario": scenario.name, "controller": getattr(controller, "name", str(controller)), "dt": dt}
    if initialise:
        info["init_seconds"] = float(core.batch.init_seconds[0])
    if faults is not None:
        info["faults"] = faults.describe()
    return _stack(rows, info=info)


def _stack(rows: list[tuple], info: dict) -> Trajectory:
    times, pos, vel, p_hat, v_hat, herding, snaps, alive = zip(*rows, strict=True)

    def maybe(seq: tuple) -> np.ndarray | None:
        return None if seq[-1] is None or any(s is None for s in seq) else np.stack(seq)

    series = {k: np.array([s[k] for s in snaps], dtype=float) for k in snaps[0]}
    return Trajectory(np.array(times), np.stack(pos), np.stack(vel), maybe(p_hat), maybe(v_hat), maybe(herding),
                      series, info, maybe(alive))
