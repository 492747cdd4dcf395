"""Desired acceleration -> desired attitude and collective thrust (SPEC §9).

World frame ENU (x east, y north, z up), body frame FLU, gravity ``-g ẑ``. Every function is written over leading
``...`` dimensions, so one call serves a drone, a swarm ``(n,)`` or a batch ``(n_envs, n)``; the converters
run the compiled row kernels of :mod:`herdsim.controllers.flight_kernels` (one implementation), the
rotation helpers at the end are numpy.

Two converters share one signature, ``(acc, yaw, mass, g, max_tilt) -> (R_d, thrust)``:

* ``"geometric"`` (default): the Lee / Mellinger construction of SPEC §9.2, thrust direction
  ``b3 = (a + g ẑ)/‖a + g ẑ‖`` and heading from the desired yaw.
* ``"paper"``: the paper's §5.3 roll/pitch/thrust formula read with *specific* thrust (SPEC §9.1, A17) and
  written in ENU: ``T = ‖(a_x', a_y', g + a_z)‖``, ``θ = asin(a_x'/T)``, ``φ = atan2(-a_y', g + a_z)``
  with ``(a_x', a_y')`` the horizontal acceleration in the yaw frame and ``R_d = Rz(ψ) Rx(φ) Ry(θ)``.
  Its thrust direction equals the geometric one; only the heading convention differs (second order).

    R_d, thrust = accel_to_attitude_thrust(acc, yaw, mass=1.325, max_tilt=np.radians(30))
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from herdsim.controllers import flight_kernels as kernels
from herdsim.controllers.flight_kernels import MIN_SPECIFIC_LIFT as MIN_SPECIFIC_LIFT  # public here too

GRAVITY = 9.81
"""Standard gravity used throughout (m/s²)."""


def _broadcast_flat(shape: tuple[int, ...], *values: np.ndarray | float) -> list[np.ndarray]:
    """Each value broadcast to ``shape`` (plus its own trailing dimensions) and flattened over ``shape``."""
    size = math.prod(shape)
    return [np.ascontiguousarray(np.broadcast_to(v, shape + v.shape[len(shape):]), dtype=float)
            .reshape(size, *v.shape[len(shape):]) for v in values]


def limit_tilt(acc: np.ndarray, g: float = GRAVITY, max_tilt: float | None = None) -> np.ndarray:
    """Clamp the vertical specific force and scale the horizontal acceleration to a tilt limit.

    The vertical component ``a_z + g`` is kept (floored at ``MIN_SPECIFIC_LIFT · g``); the horizontal part is
    scaled down so that the thrust direction tilts at most ``max_tilt`` from vertical.

    Args:
        acc: ``(..., 3)`` desired acceleration (m/s², world ENU, gravity excluded).
        g: gravity (m/s²).
        max_tilt: largest tilt of the thrust direction from vertical (rad), or None for no limit.

    Returns:
        ``(..., 3)`` limited acceleration (a new array).
    """
    a = np.asarray(acc, dtype=float)
    (flat,) = _broadcast_flat(a.shape[:-1], a)
    out = np.empty_like(flat)
    kernels.limit_tilt(flat, float(g), kernels.tilt_tangent(max_tilt), out)
    return out.reshape(a.shape)


def _convert(mode: int, acc: np.ndarray, yaw: np.ndarray | float, mass: np.ndarray | float, g: float,
             max_tilt: float | None) -> tuple[np.ndarray, np.ndarray]:
    acc = np.asarray(acc, dtype=float)
    yaw, mass = np.asarray(yaw, dtype=float), np.asarray(mass, dtype=float)
    shape = np.broadcast_shapes(acc.shape[:-1], yaw.shape, mass.shape)
    acc, yaw, mass = _broadcast_flat(shape, np.broadcast_to(acc, (*shape, 3)), yaw, mass)
    rot, thrust = np.empty((len(acc), 9)), np.empty(len(acc))
    kernels.convert(acc, yaw, mass, float(g), kernels.tilt_tangent(max_tilt), mode, rot, thrust)
    return rot.reshape(*shape, 3, 3), thrust.reshape(shape)


def accel_to_attitude_thrust(acc: np.ndarray, yaw: np.ndarray | float = 0.0, mass: float = 1.0,
                             g: float = GRAVITY, max_tilt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Geometric (Lee / Mellinger) converter: desired acceleration to ``R_d`` and collective thrust.

    ``F = m (a + g ẑ)``, ``b3 = F/‖F‖``, ``b1c = (cos ψ, sin ψ, 0)``, ``b2 = b3 × b1c / ‖·‖``,
    ``b1 = b2 × b3``, ``R_d = [b1 b2 b3]`` (columns), thrust ``‖F‖``. With ideal attitude tracking
    ``thrust · R_d ẑ / m - g ẑ`` reproduces ``acc`` (after :func:`limit_tilt`).

    Args:
        acc: ``(..., 3)`` desired acceleration (m/s², world ENU, gravity excluded).
        yaw: ``(...)`` desired heading ψ (rad, from +x toward +y), broadcast against ``acc[..., 0]``.
        mass: vehicle mass (kg), scalar or broadcast like ``yaw``.
        g: gravity (m/s²).
        max_tilt: tilt limit (rad) applied by :func:`limit_tilt`, or None.

    Returns:
        ``R_d`` ``(..., 3, 3)`` desired body-to-world rotation and ``thrust`` ``(...)`` collective thrust (N).
    """
    return _convert(kernels.GEOMETRIC, acc, yaw, mass, g, max_tilt)


def paper_attitude_thrust(ux: np.ndarray, uy: np.ndarray, az: np.ndarray | float = 0.0,
                          yaw: np.ndarray | float = 0.0, mass: float = 1.0,
                          g: float = GRAVITY) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's §5.3 attitude formula, dimensionally consistent and in ENU (SPEC §9.1).

    Specific thrust ``T = sqrt(u_x'² + u_y'² + (g + a_z)²)``, pitch ``θ = asin(u_x'/T)`` (positive tilts
    thrust toward body +x), roll ``φ = atan2(-u_y', g + a_z)`` (positive tilts thrust toward body -y), for the
    rotation ``Rz(ψ) Rx(φ) Ry(θ)``; ``(u_x', u_y')`` is ``(ux, uy)`` rotated by ``-ψ``. The paper (NED) prints
    ``θ = asin(-u_x/T)``, ``φ = asin(u_y/(T cos θ))`` with T a force; for specific T the two forms agree.

    Args:
        ux, uy: ``(...)`` desired horizontal acceleration (m/s², world ENU).
        az: ``(...)`` desired vertical acceleration (m/s², gravity excluded), e.g. from altitude hold.
        yaw: ``(...)`` heading ψ (rad).
        mass: vehicle mass (kg).
        g: gravity (m/s²).

    Returns:
        ``roll`` φ, ``pitch`` θ (rad) and ``thrust`` m·T (N), each ``(...)``.
    """
    values = [np.asarray(x, dtype=float) for x in (ux, uy, az, yaw)]
    shape = np.broadcast_shapes(*(v.shape for v in values))
    flat = _broadcast_flat(shape, *values)
    roll, pitch, specific = (np.empty(math.prod(shape)) for _ in range(3))
    kernels.paper_angles(*flat, float(g), roll, pitch, specific)
    return roll.reshape(shape), pitch.reshape(shape), mass * specific.reshape(shape)


def paper_rotation(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray | float = 0.0) -> np.ndarray:
    """``(..., 3, 3)`` rotation ``Rz(ψ) Rx(φ) Ry(θ)`` of the paper's formula (angles in rad)."""
    values = [np.asarray(x, dtype=float) for x in (roll, pitch, yaw)]
    shape = np.broadcast_shapes(*(v.shape for v in values))
    out = np.empty((math.prod(shape), 9))
    kernels.paper_rotation(*_broadcast_flat(shape, *values), out)
    return out.reshape(*shape, 3, 3)


def paper_accel_to_attitude_thrust(acc: np.ndarray, yaw: np.ndarray | float = 0.0, mass: float = 1.0,
                                   g: float = GRAVITY,
                                   max_tilt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The paper converter with the signature of :func:`accel_to_attitude_thrust` (same tilt limiting)."""
    return _convert(kernels.PAPER, acc, yaw, mass, g, max_tilt)


CONVERTERS: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    "geometric": accel_to_attitude_thrust,
    "paper": paper_accel_to_attitude_thrust,
}
"""Converters by name (``FlightConfig.converter``)."""


def get_converter(name: str) -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    """The converter called ``name`` (a key of :data:`CONVERTERS`); ``ValueError`` names the choices."""
    if name not in CONVERTERS:
        raise ValueError(f"converter = {name!r} is invalid: choose one of {', '.join(map(repr, CONVERTERS))}")
    return CONVERTERS[name]


def euler_to_matrix(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray | float = 0.0) -> np.ndarray:
    """``(..., 3, 3)`` rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (aerospace Z-Y-X order, FLU body, rad)."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
                     np.stack([-sp, cp * sr, cp * cr], -1)], -2)


def matrix_to_euler(rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z-Y-X roll, pitch, yaw (rad) of ``(..., 3, 3)`` rotations (inverse of :func:`euler_to_matrix`)."""
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    pitch = -np.arcsin(np.clip(rot[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    return roll, pitch, yaw


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation of ``(..., 4)`` quaternions w-x-y-z (normalised first)."""
    q = np.asarray(quat, dtype=float)
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """``(..., 4)`` unit quaternions w-x-y-z (w ≥ 0) of ``(..., 3, 3)`` rotations (Shepperd's method)."""
    r = np.asarray(rot, dtype=float)
    trace = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    candidates = np.stack([
        np.stack([1 + trace, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                  r[..., 1, 0] - r[..., 0, 1]], -1),
        np.stack([r[..., 2, 1] - r[..., 1, 2], 1 + 2 * r[..., 0, 0] - trace, r[..., 0, 1] + r[..., 1, 0],
                  r[..., 0, 2] + r[..., 2, 0]], -1),
        np.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0], 1 + 2 * r[..., 1, 1] - trace,
                  r[..., 1, 2] + r[..., 2, 1]], -1),
        np.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1],
                  1 + 2 * r[..., 2, 2] - trace], -1),
    ], -2)
    diag = np.stack([trace, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], -1)
    best = np.take_along_axis(candidates, np.argmax(diag, axis=-1)[..., None, None], axis=-2)[..., 0, :]
    q = best / np.linalg.norm(best, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)
