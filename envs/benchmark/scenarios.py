"""Seeded initial configurations and references for the benchmark (SPEC §8), and a named registry.

The paper's exact Fig. 3 / Fig. 4 layouts, sizes and trajectory are not recoverable (no public copy;
SPEC §8, A8), so every registered scenario is *reconstructed* from its textual facts: four free-swarming
cases over three swarm sizes (n = 10 appears; case 2 is sparse; case 4 exposes a void), a tracking case
with 1/5 informed robots, all starting connected under r_s (Assumption 2) and at rest.

    scenario = make_scenario("case3", seed=0)          # or SCENARIOS["case3"](rng, n=200)
    scenario.positions, scenario.informed, scenario.reference

User layouts go through :func:`from_positions` and get the same validation.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import PAPER, Reference, ReferenceSample, SwarmState, as_state, check_range
from herdsim.controllers.graph import connected_components, metric_graph
from herdsim.controllers.graph_kernels import (
    REFERENCE_LINE,
    REFERENCE_ROW,
    REFERENCE_STRAIGHT_THEN_CIRCLE,
    REFERENCE_TO_TARGET,
    sample_references_into,
    sequential_fill_batch,
)
from herdsim.envs.benchmark.metrics import n_components

INFORMED_FRACTION = 0.2
"""Fraction of robots that know the reference in the tracking example (PAPER §5.2)."""

RSA_JAMMING_COVERAGE = 0.547
"""Area fraction at which random sequential adsorption of discs jams (2-D); bounds :func:`annulus`."""


def _vector(owner: str, name: str, value: np.ndarray) -> np.ndarray:
    """``value`` as a read-only float ``(d,)`` array with d = 2 or 3, else ``ValueError``."""
    out = np.array(value, dtype=float)
    if out.ndim != 1 or out.shape[0] not in (2, 3) or not np.all(np.isfinite(out)):
        raise ValueError(f"{owner}.{name} = {value!r} is invalid: it must be a finite (2,) or (3,) vector")
    out.setflags(write=False)
    return out


def _axes(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors x̂, ŷ in dimension d."""
    eye = np.eye(d)
    return eye[0], eye[1]


def _kernel_row(kind: float, d: int, a: np.ndarray, b: np.ndarray, *scalars: float) -> np.ndarray:
    """A read-only ``(REFERENCE_ROW,)`` row of :func:`~herdsim.controllers.graph_kernels.sample_references_into`."""
    row = np.zeros(REFERENCE_ROW)
    row[0], row[2] = kind, d
    row[3:3 + d], row[6:6 + d] = a, b
    row[9:9 + len(scalars)] = scalars
    row.setflags(write=False)
    return row


def reference_table(references: Sequence[Reference]) -> np.ndarray | None:
    """``(len(references), REFERENCE_ROW)`` the compiled rows of ``references``, or None if one has none (a
    user's reference, a ``Delayed`` of a ``Delayed``) or their dimensions differ."""
    rows = [getattr(ref, "kernel_row", None) for ref in references]
    if not rows or any(row is None for row in rows) or len({row[2] for row in rows}) > 1:
        return None
    return np.stack(rows)


def sample_reference_table(table: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T, B, d)`` position, velocity and acceleration of the ``(B, REFERENCE_ROW)`` references of
    ``table`` (:func:`reference_table`) at ``(T, B)`` times, one compiled call."""
    times = np.ascontiguousarray(times, dtype=float)
    shape = (*times.shape, int(table[0, 2]))
    out = np.empty((3, *shape))
    sample_references_into(table, times, out[0], out[1], out[2])
    return out[0], out[1], out[2]


class CompiledReference:
    """A built-in reference, sampled by the compiled kernel from its ``kernel_row`` (one formula for the
    Python calls and the batched core's; the numpy formulas it replaced are ``tests/oracles/reference_numpy.py``).
    Takes a scalar time (``(d,)`` arrays) or an array of times (``(..., d)``)."""

    vectorized = True

    kernel_row: np.ndarray

    def __call__(self, t: float | np.ndarray) -> ReferenceSample:
        """Sample at time ``t`` (s; scalar → ``(d,)`` arrays, ``(T,)`` → ``(T, d)``)."""
        times = np.asarray(t, dtype=float)
        position, velocity, acceleration = sample_reference_table(self.kernel_row[None], times.reshape(-1, 1))
        shape = (*times.shape, position.shape[-1])
        return ReferenceSample(position.reshape(shape), velocity.reshape(shape), acceleration.reshape(shape))


@dataclass(frozen=True, eq=False)
class StraightLine(CompiledReference):
    """Constant-velocity reference ``p_t(t) = start + velocity·t``.

    Attributes:
        start: ``(d,)`` position at t = 0, metres.
        velocity: ``(d,)`` constant velocity, m/s.
    """

    vectorized = True  # takes a (T,) array of times

    start: np.ndarray
    velocity: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector("StraightLine", "start", self.start))
        object.__setattr__(self, "velocity", _vector("StraightLine", "velocity", self.velocity))
        if self.start.shape != self.velocity.shape:
            raise ValueError("StraightLine.start and .velocity must have the same dimension")

    @functools.cached_property
    def kernel_row(self) -> np.ndarray:
        return _kernel_row(REFERENCE_LINE, self.start.shape[0], self.start, self.velocity)


@dataclass(frozen=True, eq=False)
class StraightThenCircle(CompiledReference):
    """The tracking reference of SPEC §8: straight along +x, then a counter-clockwise circle.

    For ``t < straight_time`` the point moves at ``speed`` along +x from ``start``; afterwards it turns
    left onto a circle of ``radius`` at the same speed (ω = speed / radius), tangent to the straight
    segment, so position and velocity are continuous at the junction; the acceleration jumps from 0 to
    the exact centripetal value ``speed²/radius`` pointing at the centre.

    Attributes:
        start: ``(d,)`` position at t = 0, metres (z, if present, stays constant).
        speed: path speed, m/s.
        straight_time: duration of the straight segment, s.
        radius: circle radius R, metres.
    """

    vectorized = True  # takes a (T,) array of times

    start: np.ndarray
    speed: float = 2.0
    straight_time: float = 30.0
    radius: float = 40.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector("StraightThenCircle", "start", self.start))
        check_range("StraightThenCircle", "speed", self.speed, 0.0, low_open=True)
        check_range("StraightThenCircle", "straight_time", self.straight_time, 0.0)
        check_range("StraightThenCircle", "radius", self.radius, 0.0, low_open=True)

    @property
    def omega(self) -> float:
        """Angular rate on the circle, rad/s."""
        return self.speed / self.radius

    @property
    def circle_centre(self) -> np.ndarray:
        """``(d,)`` centre of the circle, metres."""
        ex, ey = _axes(self.start.shape[0])
        return self.start + self.speed * self.straight_time * ex + self.radius * ey

    @functools.cached_property
    def kernel_row(self) -> np.ndarray:
        return _kernel_row(REFERENCE_STRAIGHT_THEN_CIRCLE, self.start.shape[0], self.start, self.circle_centre,
                           self.speed, self.straight_time, self.radius, self.omega)


@dataclass(frozen=True, eq=False)
class ToTarget(CompiledReference):
    """Move from ``start`` to ``target`` at constant ``speed``, then hold (the flight mission, SPEC §8).

    Velocity steps from 0 to ``speed`` at t = 0 and back to 0 on arrival; the reported acceleration is
    0 everywhere (the two impulses are not representable). Before t = 0 the point rests at ``start``.

    Attributes:
        start: ``(d,)`` start position, metres.
        target: ``(d,)`` target position, metres.
        speed: travel speed, m/s.
    """

    vectorized = True  # takes a (T,) array of times

    start: np.ndarray
    target: np.ndarray
    speed: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _vector("ToTarget", "start", self.start))
        object.__setattr__(self, "target", _vector("ToTarget", "target", self.target))
        check_range("ToTarget", "speed", self.speed, 0.0, low_open=True)
        if self.start.shape != self.target.shape:
            raise ValueError("ToTarget.start and .target must have the same dimension")

    @functools.cached_property
    def arrival_time(self) -> float:
        """Time at which the target is reached, s."""
        return float(np.linalg.norm(self.target - self.start)) / self.speed

    @functools.cached_property
    def _velocity(self) -> np.ndarray:
        """``(d,)`` velocity while moving, m/s."""
        arrival = self.arrival_time
        return (self.target - self.start) / arrival if arrival > 0 else np.zeros_like(self.start)

    @functools.cached_property
    def kernel_row(self) -> np.ndarray:
        return _kernel_row(REFERENCE_TO_TARGET, self.start.shape[0], self.start, self._velocity, self.arrival_time)


def _unit_vectors(rng: np.random.Generator, k: int, d: int) -> np.ndarray:
    """``(k, d)`` directions uniform on the circle (d = 2) or the sphere (d = 3)."""
    if d == 2:
        angle = rng.uniform(0.0, 2.0 * np.pi, k)
        out = np.empty((k, 2))  # filled by columns: np.stack costs more than the draw at a batch's size
        out[:, 0], out[:, 1] = np.cos(angle), np.sin(angle)
        return out
    g = rng.standard_normal((k, d))
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def _sequential_fill(
    first: np.ndarray,
    n: int,
    min_distance: float,
    draw: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    attach: bool,
    max_proposals: int,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Add points one at a time, each the first proposal at least ``min_distance`` from all others.

    The result has exactly the law of the one-at-a-time accept/reject process, computed in batches.
    A batch, started with m0 points and allowed to accept at most ``cap = max(1, m0 // 16)`` more,
    draws k independent proposals ``(u_mix, u_idx, vec)``. With ``attach`` a proposal's parent is a
    uniform existing point: at the moment it is examined (m points, m0 of them old) it is the old point
    ``floor(u_idx·m0)`` when ``u_mix·m < m0`` and otherwise a uniform new point, which is uniform over
    all m; the candidate is ``parent + vec``. Without ``attach`` the candidate is ``vec`` itself. The
    compiled :func:`~herdsim.controllers.graph_kernels.sequential_fill_batch` walks a batch's proposals in
    order; proposals after the batch's last acceptance are discarded unseen (the numpy formulation it
    replaced, with a k-d tree of the old points, is ``tests/oracles/layout_numpy.py``).

    Args:
        first: ``(m0, d)`` initial points (m0 ≥ 1).
        n: total number of points wanted.
        min_distance: a proposal closer than this to any point is rejected, metres.
        draw: ``k -> (u_mix (k,), u_idx (k,), vec (k, d))`` independent proposals (uniforms in [0, 1)).
        attach: candidates are offsets ``vec`` from a random existing point (else absolute positions).
        max_proposals: give up after this many proposals.

    Returns:
        ``(points (n, d), parent (n,))`` (parent −1 for initial or parentless points), or ``None`` if
        ``max_proposals`` ran out.
    """
    m, d = first.shape
    points = np.empty((n, d))
    parent = np.full(n, -1, dtype=np.int64)
    points[:m] = first
    used, rate, hashed = 0, 1.0, 0
    head, chain = np.full(1 << max(4, (2 * n - 1).bit_length()), -1, dtype=np.int64), np.full(n, -1, dtype=np.int64)
    rows = np.ascontiguousarray
    while m < n:
        if used >= max_proposals:
            return None
        m0 = m
        cap = min(n - m0, max(1, m0 // 16))
        k = int(min(4096, 1.25 * cap / rate + 4))
        u_mix, u_idx, vec = draw(k)
        m, last = sequential_fill_batch(points, parent, head, chain, hashed, m0, cap,
                                        rows(u_mix, dtype=float), rows(u_idx, dtype=float), rows(vec, dtype=float),
                                        float(min_distance), bool(attach))
        used, hashed = used + last + 1, m
        rate = min(1.0, max(m - m0, 0.5) / (last + 1))
    return points, parent


def attachment_cloud(
    n: int,
    spacing: float,
    rng: np.random.Generator,
    d: int = 2,
    min_separation_factor: float = 0.35,
    *,
    r_s: float = PAPER.r_s,
) -> np.ndarray:
    """Random connected cloud by consecutive attachment (the SPEC §8 generator), centred on the origin.

    Points are added one at a time at distance ``U(0.5, 1)·spacing`` and a uniformly random bearing from
    a uniformly random existing point; a point closer than ``min_separation_factor·spacing`` to any other
    is rejected and redrawn. Every point is closer than ``spacing`` to its parent, so the cloud is
    connected under any ``r_s ≥ spacing`` (checked on the parent links before returning). Measured mean
    nearest-neighbour distance (2-D): ≈ 3.4 m (n = 10, spacing 6), 4.1 m (n = 50, 8.4), 2.8 m
    (n = 100, 6), 2.5 m (n = 1000, 6): the cloud gets denser as it grows. Cost ≈ linear in n
    (≈ 0.2–0.3 s for n = 5000).

    Args:
        n: number of points (≥ 1).
        spacing: attachment spacing s, metres.
        rng: random generator (the only source of randomness).
        d: dimension, 2 or 3.
        min_separation_factor: rejection distance as a fraction of ``spacing``, in [0, 1).
        r_s: sensing range the cloud must be connected under, metres (requires ``spacing ≤ r_s``).

    Returns:
        ``(n, d)`` positions in metres, centroid at the origin.

    Raises:
        ValueError: on invalid arguments, or ``spacing > r_s`` (connectivity could not be guaranteed).
    """
    check_range("attachment_cloud", "n", n, 1)
    check_range("attachment_cloud", "spacing", spacing, 0.0, low_open=True)
    check_range("attachment_cloud", "d", d, 2, 3)
    check_range("attachment_cloud", "min_separation_factor", min_separation_factor, 0.0, 1.0, high_open=True)
    if spacing > r_s:
        raise ValueError(
            f"attachment_cloud.spacing = {spacing} exceeds r_s = {r_s}: the cloud would not be connected "
            "by construction; use spacing <= r_s"
        )

    def draw(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = rng.random((2, k))
        return u[0], u[1], spacing * rng.uniform(0.5, 1.0, k)[:, None] * _unit_vectors(rng, k, d)

    min_distance = min_separation_factor * spacing
    grown = _sequential_fill(np.zeros((1, d)), n, min_distance, draw, True, 1000 * n + 10_000)
    if grown is None:  # pragma: no cover - the cloud's rim always has room while the factor is < 1
        raise RuntimeError(f"attachment_cloud: could not place {n} points (min_separation_factor too large?)")
    points, parent = grown
    link = np.linalg.norm(points[1:] - points[parent[1:]], axis=1)
    if link.size and not np.all(link < r_s):
        raise ValueError(f"attachment_cloud: a parent link reached {link.max():.6f} m >= r_s = {r_s}")
    return points - points.mean(axis=0)


def annulus(
    n: int,
    r_inner: float,
    r_outer: float,
    min_spacing: float,
    rng: np.random.Generator,
    *,
    r_s: float = PAPER.r_s,
    attempts: int = 20,
) -> np.ndarray:
    """Random points in a ring (area-uniform, random sequential adsorption), connected under ``r_s``.

    Candidates are drawn uniformly over the annulus area and kept when at least ``min_spacing`` from
    every kept point; the whole layout is redrawn (up to ``attempts`` times) until its r_s-graph is
    connected.

    Args:
        n: number of points (≥ 2).
        r_inner: inner radius, metres (≥ 0).
        r_outer: outer radius, metres (> r_inner).
        min_spacing: minimum pairwise distance, metres (≥ 0).
        rng: random generator.
        r_s: sensing range for the connectivity requirement, metres.
        attempts: number of layouts to try before giving up.

    Returns:
        ``(n, 2)`` positions in metres, ring centred on the origin.

    Raises:
        ValueError: if the ring cannot hold n points at that spacing (beyond the 2-D random-packing limit
            of ``RSA_JAMMING_COVERAGE``, or no layout found), or no connected layout was found.
    """
    check_range("annulus", "n", n, 2)
    check_range("annulus", "r_inner", r_inner, 0.0)
    check_range("annulus", "r_outer", r_outer, r_inner, low_open=True)
    check_range("annulus", "min_spacing", min_spacing, 0.0)
    check_range("annulus", "attempts", attempts, 1)
    area = np.pi * (r_outer**2 - r_inner**2)
    capacity = RSA_JAMMING_COVERAGE * area / (np.pi * (min_spacing / 2.0) ** 2) if min_spacing > 0 else np.inf
    if n > 0.9 * capacity:
        raise ValueError(
            f"annulus: {n} points with min_spacing {min_spacing} m do not fit a random packing of the ring "
            f"{r_inner}-{r_outer} m (about {int(capacity)} at jamming; keep n below {int(0.9 * capacity)})"
        )

    def draw(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        radius = np.sqrt(rng.uniform(r_inner**2, r_outer**2, k))
        return np.zeros(k), np.zeros(k), radius[:, None] * _unit_vectors(rng, k, 2)

    components = 0
    for _ in range(attempts):
        grown = _sequential_fill(draw(1)[2], n, min_spacing, draw, False, 2000 * n)
        if grown is None:
            continue
        components = connected_components(metric_graph(grown[0], r_s))[0]
        if components == 1:
            return grown[0]
    raise ValueError(
        f"annulus: no connected layout of {n} points in the ring {r_inner}-{r_outer} m (min_spacing "
        f"{min_spacing} m, r_s {r_s} m) in {attempts} attempts (last: {components} components); "
        "use more points or a narrower ring"
    )


@dataclass(frozen=True, eq=False)
class Scenario:
    """An episode's initial condition: positions, velocities, informed robots, reference and horizon.

    Arrays are stored as read-only float/bool copies (copy before integrating in place).

    Attributes:
        name: scenario name (registry key, or ``"custom"``).
        positions: ``(n, d)`` initial positions, metres, d = 2 or 3, n ≥ 2.
        velocities: ``(n, d)`` initial velocities, m/s (``None`` → zeros: robots start at rest).
        informed: ``(n,)`` bool mask of robots that know ``reference`` (``None`` → all False).
        reference: time-varying target of the virtual centre (``None`` for free swarming).
        duration: episode horizon, s.
        r_s: sensing range r_s used for the connectivity check, metres.
        description: one line for logs and figure captions.
        reconstructed: True when the layout reconstructs a paper figure whose exact data are unknown.
        require_connected: reject a start whose r_s-graph is disconnected (Assumption 2).
    """

    name: str
    positions: np.ndarray
    velocities: np.ndarray | None = None
    informed: np.ndarray | None = None
    reference: Reference | None = None
    duration: float = 100.0
    r_s: float = PAPER.r_s
    description: str = ""
    reconstructed: bool = True
    require_connected: bool = True

    def __post_init__(self) -> None:
        where = f"Scenario {self.name!r}"
        positions = np.array(self.positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] not in (2, 3):
            raise ValueError(f"{where}: positions must be an (n, 2) or (n, 3) array, got {positions.shape}")
        n, d = positions.shape
        if n < 2:
            raise ValueError(f"{where}: need at least 2 robots, got {n}")
        if not np.all(np.isfinite(positions)):
            bad = np.flatnonzero(~np.all(np.isfinite(positions), axis=1))
            raise ValueError(f"{where}: positions contain NaN/inf (robots {bad[:10].tolist()})")
        velocities = np.zeros_like(positions) if self.velocities is None else np.array(self.velocities, float)
        if velocities.shape != positions.shape or not np.all(np.isfinite(velocities)):
            raise ValueError(
                f"{where}: velocities must be a finite array shaped like positions {positions.shape}, "
                f"got {velocities.shape}"
            )
        informed = np.zeros(n, bool) if self.informed is None else np.asarray(self.informed)
        if informed.dtype != bool or informed.shape != (n,):
            raise ValueError(
                f"{where}: informed must be an (n,) = ({n},) bool mask, got {informed.dtype} {informed.shape}"
            )
        check_range(where, "duration", self.duration, 0.0, low_open=True)
        check_range(where, "r_s", self.r_s, 0.0, low_open=True)
        if self.reference is None and informed.any():
            raise ValueError(f"{where}: {int(informed.sum())} robots are informed but there is no reference")
        if self.reference is not None:
            if not informed.any():
                raise ValueError(f"{where}: a reference is given but no robot is informed of it")
            sample = self.reference(0.0)
            if np.shape(sample.position) != (d,) or np.shape(sample.velocity) != (d,):
                raise ValueError(
                    f"{where}: the reference returns shape {np.shape(sample.position)} at t = 0, "
                    f"positions have d = {d}"
                )
        if self.require_connected and n_components(positions, self.r_s) > 1:  # compiled, no edge list
            count, labels = connected_components(metric_graph(positions, self.r_s))  # the sizes, for the message
            if count > 1:
                sizes = np.sort(np.bincount(labels))[::-1]
                raise ValueError(
                    f"{where}: initial positions are not connected under r_s = {self.r_s} m ({count} "
                    f"components of sizes {sizes[:8].tolist()}); Assumption 2 needs a connected start "
                    "(pass require_connected=False to allow it)"
                )
        for name, value in (("positions", positions), ("velocities", velocities), ("informed", informed)):
            value = value.copy()
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.positions.shape[0]

    @property
    def dim(self) -> int:
        """Spatial dimension d (2 or 3)."""
        return self.positions.shape[1]

    @property
    def n_informed(self) -> int:
        """Number of informed robots."""
        return int(self.informed.sum())

    def initial_state(self) -> SwarmState:
        """The start as a :class:`SwarmState` at t = 0 (writable float64 copies)."""
        return as_state(self.positions, self.velocities, 0.0)


def informed_mask(
    informed: int | np.ndarray | None,
    n: int,
    *,
    has_reference: bool,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Resolve an ``informed`` argument to an ``(n,)`` bool mask.

    Args:
        informed: ``None`` (no robot without a reference; ``round(n·INFORMED_FRACTION)`` ≥ 1 random robots
            with one), an int count k (k random robots), an ``(n,)`` bool mask, or an array of indices.
        n: number of robots.
        has_reference: whether the scenario has a reference.
        rng: generator for random choices (``None`` → ``np.random.default_rng(0)``, deterministic).

    Returns:
        ``(n,)`` bool mask.

    Raises:
        ValueError: more informed robots than robots, out-of-range or repeated indices, a wrong mask shape.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    if informed is None:
        if not has_reference:
            return np.zeros(n, bool)
        informed = max(1, round(n * INFORMED_FRACTION))
    if np.ndim(informed) == 0:
        k = informed
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or not 0 <= k <= n:
            raise ValueError(
                f"informed = {k!r} is invalid: the informed count must be an int in [0, n = {n}]"
            )
        mask = np.zeros(n, bool)
        mask[rng.choice(n, size=int(k), replace=False)] = True
        return mask
    arr = np.asarray(informed)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise ValueError(f"informed mask has shape {arr.shape}, expected ({n},)")
        return arr.copy()
    if not np.issubdtype(arr.dtype, np.integer) or arr.ndim != 1:
        raise ValueError(f"informed must be None, an int, an (n,) bool mask or 1-D indices; got {arr.dtype}")
    if arr.size > n or np.unique(arr).size != arr.size or (arr.size and (arr.min() < 0 or arr.max() >= n)):
        raise ValueError(
            f"informed indices are invalid: {arr.size} indices for {n} robots; they must be distinct and in "
            f"[0, {n})"
        )
    mask = np.zeros(n, bool)
    mask[arr] = True
    return mask


def from_positions(
    positions: np.ndarray,
    *,
    velocities: np.ndarray | None = None,
    reference: Reference | None = None,
    informed: int | np.ndarray | None = None,
    duration: float = 100.0,
    r_s: float = PAPER.r_s,
    name: str = "custom",
    description: str = "user-supplied initial positions",
    require_connected: bool = True,
    rng: np.random.Generator | None = None,
) -> Scenario:
    """A :class:`Scenario` from any user layout (validated like the registered ones).

    Args:
        positions: ``(n, d)`` positions, metres (d = 2 or 3).
        velocities: ``(n, d)`` velocities, m/s (default: at rest).
        reference: optional reference ``t -> ReferenceSample`` with ``(d,)`` fields.
        informed: see :func:`informed_mask` (default with a reference: 1/5 of the robots at random).
        duration: horizon, s.
        r_s: sensing range for the connectivity check, metres.
        name: scenario name.
        description: one-line description.
        require_connected: reject a disconnected start.
        rng: generator for choosing informed robots (default ``np.random.default_rng(0)``).

    Returns:
        The validated scenario (``reconstructed=False``).
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2:
        raise ValueError(f"Scenario {name!r}: positions must be an (n, d) array, got shape {positions.shape}")
    mask = informed_mask(informed, positions.shape[0], has_reference=reference is not None, rng=rng)
    return Scenario(
        name, positions, velocities, mask, reference, duration, r_s, description,
        reconstructed=False, require_connected=require_connected,
    )


def case1(rng: np.random.Generator, *, n: int = 10, spacing: float = 6.0, duration: float = 100.0,
          r_s: float = PAPER.r_s) -> Scenario:
    """Fig. 3 case 1 (reconstructed): 10 robots, random cloud, attachment spacing 6 m (nn ≈ 3.4 m)."""
    return Scenario("case1", attachment_cloud(n, spacing, rng, r_s=r_s), duration=duration, r_s=r_s,
                    description=f"case 1: {n} robots, random cloud, attachment spacing {spacing} m")


def case2(rng: np.random.Generator, *, n: int = 50, spacing: float = 8.4, duration: float = 100.0,
          r_s: float = PAPER.r_s) -> Scenario:
    """Fig. 3 case 2 (reconstructed): 50 robots, sparse cloud, attachment spacing 8.4 m (nn ≈ 4.1 m)."""
    return Scenario("case2", attachment_cloud(n, spacing, rng, r_s=r_s), duration=duration, r_s=r_s,
                    description=f"case 2: {n} robots, sparse random cloud, attachment spacing {spacing} m")


def case3(rng: np.random.Generator, *, n: int = 100, spacing: float = 6.0, duration: float = 100.0,
          r_s: float = PAPER.r_s) -> Scenario:
    """Fig. 3 case 3 (reconstructed): 100 robots, dense cloud, attachment spacing 6 m (nn ≈ 2.8 m)."""
    return Scenario("case3", attachment_cloud(n, spacing, rng, r_s=r_s), duration=duration, r_s=r_s,
                    description=f"case 3: {n} robots, dense random cloud, attachment spacing {spacing} m")


def case4(rng: np.random.Generator, *, n: int = 100, r_inner: float = 18.0, r_outer: float = 28.0,
          min_spacing: float = 2.5, duration: float = 100.0, r_s: float = PAPER.r_s) -> Scenario:
    """Fig. 3 case 4 (reconstructed): 100 robots in a ring of radii 18–28 m (leaves [11] a void)."""
    return Scenario("case4", annulus(n, r_inner, r_outer, min_spacing, rng, r_s=r_s), duration=duration,
                    r_s=r_s, description=f"case 4: {n} robots in a ring {r_inner}-{r_outer} m, "
                    f"min spacing {min_spacing} m")


def track(rng: np.random.Generator, *, n: int = 50, spacing: float = 6.0, n_informed: int | None = None,
          speed: float = 2.0, straight_time: float = 30.0, radius: float = 40.0, duration: float = 120.0,
          r_s: float = PAPER.r_s) -> Scenario:
    """Fig. 4 tracking (reconstructed): 50 robots, 1/5 informed, 2 m/s straight then a 40 m circle.

    The start is a case-3-like cloud; the :class:`StraightThenCircle` reference starts at its centroid
    (the origin); ``n_informed`` robots (default ``round(n / 5)``) are chosen at random.
    """
    positions = attachment_cloud(n, spacing, rng, r_s=r_s)
    reference = StraightThenCircle(positions.mean(axis=0), speed, straight_time, radius)
    mask = informed_mask(n_informed, n, has_reference=True, rng=rng)
    return Scenario("track", positions, None, mask, reference, duration, r_s,
                    f"tracking: {n} robots ({int(mask.sum())} informed), {speed} m/s straight for "
                    f"{straight_time} s then a circle of R = {radius} m")


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "case1": case1,
    "case2": case2,
    "case3": case3,
    "case4": case4,
    "track": track,
}
"""Registered scenario factories ``name -> f(rng, **overrides) -> Scenario`` (all reconstructed)."""


def make_scenario(name: str, seed: int | None = None, **overrides: object) -> Scenario:
    """Build a registered scenario.

    Args:
        name: a key of :data:`SCENARIOS`.
        seed: seed of the ``numpy.random.Generator`` that draws the layout (``None`` → fresh entropy).
        **overrides: keyword parameters of the factory (e.g. ``n=200``, ``duration=150.0``).

    Returns:
        The scenario; the same seed and overrides give identical arrays.

    Raises:
        ValueError: unknown name or override (the message lists the valid ones).
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: choose one of {', '.join(map(repr, SCENARIOS))}")
    factory = SCENARIOS[name]
    allowed = [p.name for p in inspect.signature(factory).parameters.values() if p.kind is p.KEYWORD_ONLY]
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ValueError(f"scenario {name!r} has no parameter {unknown}: valid overrides are {allowed}")
    return factory(np.random.default_rng(seed), **overrides)


def scenario_parameters(name: str) -> dict[str, object]:
    """Default overridable parameters of a registered scenario (for CLIs and result files)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: choose one of {', '.join(map(repr, SCENARIOS))}")
    params = inspect.signature(SCENARIOS[name]).parameters.values()
    return {p.name: p.default for p in params if p.kind is p.KEYWORD_ONLY}


__all__ = [
    "INFORMED_FRACTION",
    "SCENARIOS",
    "Scenario",
    "StraightLine",
    "StraightThenCircle",
    "ToTarget",
    "annulus",
    "attachment_cloud",
    "case1",
    "case2",
    "case3",
    "case4",
    "from_positions",
    "informed_mask",
    "make_scenario",
    "scenario_parameters",
    "track",
]


@dataclass(frozen=True, eq=False)
class Delayed:
    """A reference started ``t0`` seconds late: ``Delayed(ref, t0)(t) = ref(t − t0)``.

    Attributes:
        reference: the reference to shift.
        t0: start time, s.
    """

    reference: Reference
    t0: float

    @property
    def vectorized(self) -> bool:
        """Takes a ``(T,)`` array of times when the shifted reference does."""
        return bool(getattr(self.reference, "vectorized", False))

    @functools.cached_property
    def kernel_row(self) -> np.ndarray | None:
        """The shifted reference's compiled row with this delay, or None (a user's reference, or a delay of a
        delay: ``(t − t0) − t1`` is not ``t − (t0 + t1)`` in floating point)."""
        inner = getattr(self.reference, "kernel_row", None)
        if inner is None or inner[1] != 0.0:
            return None
        row = inner.copy()
        row[1] = self.t0
        row.setflags(write=False)
        return row

    def __call__(self, t: float | np.ndarray) -> ReferenceSample:
        if self.kernel_row is not None:
            return CompiledReference.__call__(self, t)
        return self.reference(np.asarray(t, dtype=float) - self.t0)
