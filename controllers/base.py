"""The one call shape every swarm controller shares, and parameter validation helpers.

A controller is stateful only where the paper's scheme is (the negotiated virtual centre):

    controller.reset(state, informed=mask, reference=ref)   # once per episode
    u = controller(state, dt)                                # (n, d) accelerations, paper units

so the point-mass backend, the MuJoCo backend and the RL envs drive every law the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class SwarmSpec:
    """The constants of the paper's swarm that every layer shares (Table 1, SPEC §7): the one home of r_b,
    r_s, m and a_max. The laws' parameters, the scenarios, the env config and the flight take their
    defaults from :data:`PAPER`; an env's own spec is ``SwarmEnvConfig.spec``, and the scripted policies
    built for an env (``policies.scripted_policy``) take it from there, so a policy never disagrees with
    the env about r_s or the sectors."""

    r_b: float = 1.5
    """Body size r_b, m (a radius: 2 r_b is the touching distance, SPEC A7)."""
    r_s: float = 8.4
    """Sensing range r_s, m: metric neighbours, negotiation links, line-of-sight sectors."""
    n_sectors: int = 6
    """Number m of vision sectors."""
    a_max: float = 4.0
    """Bound of each horizontal acceleration component, m/s² (≈ g·tan 22°, the flight's command limit)."""

    def __post_init__(self) -> None:
        check_range("SwarmSpec", "r_b", self.r_b, 0.0, low_open=True)
        check_range("SwarmSpec", "r_s", self.r_s, 2 * self.r_b, low_open=True)
        if isinstance(self.n_sectors, bool) or not isinstance(self.n_sectors, (int, np.integer)) or self.n_sectors < 3:
            raise ValueError(f"SwarmSpec.n_sectors = {self.n_sectors!r} is invalid: it must be an integer >= 3")
        check_range("SwarmSpec", "a_max", self.a_max, 0.0, low_open=True)


@dataclass(frozen=True)
class SwarmState:
    """Kinematic state of the swarm as a controller sees it (paper units).

    Attributes:
        positions: ``(n, d)`` positions in metres (d = 2 for the planar law).
        velocities: ``(n, d)`` velocities in m/s.
        time: simulation time in seconds.
    """

    positions: np.ndarray
    velocities: np.ndarray
    time: float = 0.0


@dataclass(frozen=True)
class ReferenceSample:
    """A reference (virtual-centre target) at one instant: ``(d,)`` position, velocity, acceleration."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class Reference(Protocol):
    """A time-varying reference ``t ↦ (p_t, v_t, a_t)`` for the tracking protocol (eq. 8a).

    A reference that also takes a ``(T,)`` array of times and returns ``(T, d)`` arrays says so with a
    class attribute ``vectorized = True``; :func:`sample_reference` then samples it in one call.
    """

    def __call__(self, t: float) -> ReferenceSample: ...


def sample_reference(reference: Reference, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T, d)`` position, velocity and acceleration of ``reference`` at ``times`` ``(T,)`` (s): one call
    for a ``vectorized`` reference, one call per time otherwise."""
    if getattr(reference, "vectorized", False):
        s = reference(times)
        return s.position, s.velocity, s.acceleration
    samples = [reference(float(t)) for t in times]
    return tuple(np.stack([np.asarray(getattr(s, field), dtype=float) for s in samples])
                 for field in ("position", "velocity", "acceleration"))


@runtime_checkable
class SwarmController(Protocol):
    """Swarm law: state in, accelerations ``(n, d)`` out (m/s², paper units)."""

    name: str

    def reset(
        self, state: SwarmState, *, informed: np.ndarray | None = None, reference: Reference | None = None
    ) -> None:
        """Start an episode at ``state``; ``informed`` is an ``(n,)`` bool mask of robots that know
        ``reference`` (ignored by laws without a reference)."""
        ...

    def __call__(self, state: SwarmState, dt: float) -> np.ndarray:
        """Accelerations ``(n, d)`` for the control step of length ``dt`` seconds starting at ``state``."""
        ...


def check_range(owner: str, name: str, value: float, low: float | None = None, high: float | None = None,
                *, low_open: bool = False, high_open: bool = False) -> None:
    """Raise ``ValueError`` naming ``owner.name``, its value and the allowed range if out of range."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    try:  # True is an int to Python, never a number here; an int beyond float range is not finite either
        ok = ok and math.isfinite(value)
    except OverflowError:
        ok = False
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        lo = "-inf" if low is None else f"{low}"
        hi = "inf" if high is None else f"{high}"
        interval = f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be a finite number in {interval}")


def check_choice(owner: str, name: str, value: object, choices: tuple) -> None:
    """Raise ``ValueError`` naming ``owner.name`` if ``value`` is not one of ``choices``."""
    try:
        ok = any(isinstance(value, type(c)) and isinstance(value, bool) <= isinstance(c, bool) and value == c
                 for c in choices)
    except (TypeError, ValueError):  # arrays and other values without a plain truth value
        ok = False
    if not ok:
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: choose one of {', '.join(map(repr, choices))}")


def describe(params: object) -> dict:
    """Plain-dict view of a parameter dataclass (for logs and result files)."""
    return {f.name: getattr(params, f.name) for f in fields(params)}


def as_state(positions: np.ndarray, velocities: np.ndarray, time: float = 0.0) -> SwarmState:
    """Validate shapes and build a :class:`SwarmState` (float64 copies)."""
    p = np.array(positions, dtype=float)
    v = np.array(velocities, dtype=float)
    if p.ndim != 2 or p.shape != v.shape or p.shape[1] not in (2, 3):
        raise ValueError(
            f"positions and velocities must both be (n, d) arrays with d = 2 or 3; got {p.shape} and {v.shape}"
        )
    return SwarmState(p, v, time)


PAPER = SwarmSpec()
"""The paper's values: r_b = 1.5 m, r_s = 8.4 m, m = 6 sectors, a_max = 4 m/s²."""
