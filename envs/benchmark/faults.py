"""Fault injection: who fails when, plus the network and sensing models, as one validated description.

:class:`FailureSchedule` is pure data (events ``(time, robots)``), so any backend can replay it: the
point-mass backend freezes a failed robot, a MuJoCo backend cuts its motors. :class:`RandomFailures` is
the same drawn per episode (a fraction of the robots, chosen from the episode's generator); both resolve to
a schedule through ``schedule(n, rng)``, which is how the core takes them (``SwarmEnvConfig.failures``).
:class:`FaultConfig` bundles a schedule (or a random fraction resolved per episode) with
:class:`~herdsim.controllers.comms.CommsParams` and :class:`~herdsim.controllers.sensing.SensingParams`
, prints itself for result tables, and maps onto the core's robustness fields
(:meth:`FaultConfig.env_fields`; nothing is patched into a controller). It holds no seed: every draw
(failing robots, packet fates, noise) comes from the episode's one generator, seeded by the runner::

    faults = FaultConfig(failure_fraction=0.1, failure_time=20.0, comms=CommsParams(loss=0.2))
    traj = simulate(make_scenario("case3", seed=0), make_controller("shepherding"), faults=faults, seed=3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import check_range
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.sensing import SensingParams


@dataclass(frozen=True)
class FailureEvent:
    """``robots`` (indices into the scenario's robots) fail at ``time`` s."""

    time: float
    robots: tuple[int, ...]

    def __post_init__(self) -> None:
        check_range("FailureEvent", "time", self.time, 0.0)
        robots = tuple(int(r) for r in np.asarray(self.robots, dtype=np.int64).reshape(-1))
        if any(r < 0 for r in robots) or not np.array_equal(np.asarray(self.robots).reshape(-1), robots):
            raise ValueError(f"FailureEvent.robots = {self.robots!r} is invalid: it must hold indices ≥ 0")
        object.__setattr__(self, "robots", robots)


@dataclass(frozen=True)
class FailureSchedule:
    """Who fails when: a tuple of :class:`FailureEvent`; every robot fails at most once.

    A robot failing at ``t_f`` takes part in every control step that starts before ``t_f`` and in none
    after; every state recorded at ``t ≥ t_f`` shows it failed.
    """

    events: tuple[FailureEvent, ...] = ()

    def __post_init__(self) -> None:
        events = tuple(self.events)
        if not all(isinstance(e, FailureEvent) for e in events):
            raise ValueError("FailureSchedule.events must be FailureEvent instances")
        robots = [r for e in events for r in e.robots]
        if len(set(robots)) != len(robots):
            twice = sorted({r for r in robots if robots.count(r) > 1})
            raise ValueError(f"FailureSchedule.events is invalid: robots {twice[:10]} fail more than once")
        object.__setattr__(self, "events", events)

    @classmethod
    def at(cls, time: float, robots: np.ndarray | tuple[int, ...]) -> FailureSchedule:
        """One event: ``robots`` fail at ``time`` s."""
        return cls((FailureEvent(time, tuple(np.asarray(robots).reshape(-1).tolist())),))

    @property
    def robots(self) -> tuple[int, ...]:
        """Every robot that fails, in event order."""
        return tuple(r for e in self.events for r in e.robots)

    def failure_times(self, n: int) -> np.ndarray:
        """``(n,)`` failure time of each robot in s (inf: never fails); ``ValueError`` for an index ≥ n."""
        times = np.full(n, np.inf)
        for event in self.events:
            idx = np.asarray(event.robots, dtype=np.int64)
            if idx.size and idx.max() >= n:
                raise ValueError(f"FailureSchedule: robot index {int(idx.max())} is out of range for n = {n}")
            times[idx] = event.time
        return times

    def failed(self, t: float, n: int) -> np.ndarray:
        """``(n,)`` bool, robots failed by time ``t`` s."""
        return self.failure_times(n) <= t

    def describe(self) -> str:
        """One line for tables, e.g. ``'10 robots at 20 s'``."""
        if not self.events:
            return "none"
        return "; ".join(f"{len(e.robots)} robots at {e.time:g} s" for e in self.events)

    def count(self, n: int) -> int:
        """How many of ``n`` robots fail (``ValueError`` for an index ≥ n)."""
        self.failure_times(n)
        return len(self.robots)

    def schedule(self, n: int, rng: np.random.Generator | None = None) -> FailureSchedule:
        """This schedule, checked against a swarm of ``n`` robots (the interface of :class:`RandomFailures`)."""
        self.failure_times(n)
        return self


def random_failures(n: int, fraction: float, t_fail: float, rng: np.random.Generator) -> FailureSchedule:
    """``round(fraction · n)`` distinct robots, chosen uniformly at random, fail at ``t_fail`` s.

    Args:
        n: number of robots.
        fraction: fraction in [0, 1) of the robots that fail.
        t_fail: failure time, s.
        rng: generator for the choice.
    """
    check_range("random_failures", "fraction", fraction, 0.0, 1.0, high_open=True)
    count = round(fraction * n)
    return FailureSchedule.at(t_fail, np.sort(rng.choice(n, size=count, replace=False)))


@dataclass(frozen=True)
class RandomFailures:
    """``round(fraction · n)`` robots, drawn per episode from its generator, fail at ``time`` s.

    The random counterpart of an explicit :class:`FailureSchedule` (:func:`random_failures` draws it), e.g.
    ``SwarmEnvConfig(failures=RandomFailures(0.1, time=10.0))``: a new set of robots at every reset.
    """

    fraction: float
    """Fraction in [0, 1) of the robots that fail (0: none)."""
    time: float = 0.0
    """Time in s (≥ 0) after the episode start at which they fail."""

    def __post_init__(self) -> None:
        check_range("RandomFailures", "fraction", self.fraction, 0.0, 1.0, high_open=True)
        check_range("RandomFailures", "time", self.time, 0.0)

    def count(self, n: int) -> int:
        """How many of ``n`` robots fail."""
        return round(self.fraction * n)

    def schedule(self, n: int, rng: np.random.Generator) -> FailureSchedule:
        """A schedule for ``n`` robots, the failing ones drawn from ``rng`` (nothing drawn for fraction 0)."""
        if self.fraction == 0.0:
            return FailureSchedule()
        return random_failures(n, self.fraction, self.time, rng)

    def describe(self) -> str:
        """One line for tables, e.g. ``'10 % at 20 s'``."""
        return f"{100 * self.fraction:g} % at {self.time:g} s" if self.fraction > 0.0 else "none"


@dataclass(frozen=True)
class FaultConfig:
    """Everything that departs from the paper's ideal setting, for one run (all optional).

    Give failures either as an explicit ``failures`` schedule or as ``failure_fraction`` of the robots
    (chosen from the episode's generator) failing at ``failure_time``.
    """

    failures: FailureSchedule | None = None
    """Explicit failure schedule (robot indices of the scenario)."""
    failure_fraction: float = 0.0
    """Fraction in [0, 1) of the robots that fail at ``failure_time`` (random robots; 0: none)."""
    failure_time: float = 0.0
    """Time in s (≥ 0) at which the ``failure_fraction`` robots fail."""
    comms: CommsParams | None = None
    """Message model of the negotiation protocol (None: the paper's ideal network)."""
    sensing: SensingParams | None = None
    """Sensing noise and field of view (None: exact sensing)."""

    def __post_init__(self) -> None:
        owner = "FaultConfig"
        check_range(owner, "failure_fraction", self.failure_fraction, 0.0, 1.0, high_open=True)
        check_range(owner, "failure_time", self.failure_time, 0.0)
        if self.failures is not None and self.failure_fraction > 0.0:
            raise ValueError(f"{owner}.failures and {owner}.failure_fraction are both set: give one of them")
        if self.failures is not None and not isinstance(self.failures, FailureSchedule):
            raise ValueError(f"{owner}.failures = {self.failures!r} is invalid: it must be a FailureSchedule")
        if self.comms is not None and not isinstance(self.comms, CommsParams):
            raise ValueError(f"{owner}.comms = {self.comms!r} is invalid: it must be a CommsParams")
        if self.sensing is not None and not isinstance(self.sensing, SensingParams):
            raise ValueError(f"{owner}.sensing = {self.sensing!r} is invalid: it must be a SensingParams")

    @property
    def failure_spec(self) -> FailureSchedule | RandomFailures:
        """The failures as one object: the explicit schedule, or :class:`RandomFailures`."""
        if self.failures is not None:
            return self.failures
        return RandomFailures(self.failure_fraction, self.failure_time)

    def schedule(self, n: int, rng: np.random.Generator) -> FailureSchedule:
        """The failure schedule for a swarm of ``n`` robots (draws the random fraction from ``rng``)."""
        return self.failure_spec.schedule(n, rng)

    def env_fields(self) -> dict[str, object]:
        """These faults as the core's robustness fields, ``SwarmEnvConfig(**faults.env_fields(), ...)``:
        ``failures`` (the schedule or :class:`RandomFailures`; None when nobody fails), ``comms`` and
        ``sensing`` (None where ideal: loss 0, no delay, exact sensing give the paper's results exactly).
        The random draws come from the generator given to the core's reset."""
        failing = self.failures is not None or self.failure_fraction > 0.0
        return {
            "failures": self.failure_spec if failing else None,
            "comms": None if self.comms is None or self.comms.ideal else self.comms,
            "sensing": None if self.sensing is None or self.sensing.ideal else self.sensing,
        }

    def describe(self) -> dict[str, object]:
        """Flat dict for result tables (ideal parts read as 0 / None / 'none')."""
        comms = self.comms or CommsParams()
        sensing = self.sensing or SensingParams()
        return {
            "failures": self.failure_spec.describe(),
            "loss": comms.loss,
            "delay_s": comms.delay,
            "jitter_s": comms.jitter,
            "jitter_distribution": comms.jitter_distribution,
            "bandwidth": comms.bandwidth,
            "position_noise_m": sensing.position_noise,
            "velocity_noise_mps": sensing.velocity_noise,
            "self_position_noise_m": sensing.self_position_noise,
            "self_velocity_noise_mps": sensing.self_velocity_noise,
            "field_of_view_deg": round(math.degrees(sensing.field_of_view), 6),
        }
