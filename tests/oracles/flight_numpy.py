"""numpy oracles of the flight kernels: the numpy flight stack herdsim ran before issue 11, kept verbatim.

``herdsim.controllers.flight_kernels`` is the one implementation in the package; these functions are what
it must equal (tests/test_flight_kernels.py). ``physics_step`` is the body of the old
``QuadrotorSwarm._physics_steps`` loop (everything but the MuJoCo integration).
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY = 9.81
MIN_SPECIFIC_LIFT = 0.05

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
    out = np.array(acc, dtype=float)
    lift = np.maximum(out[..., 2] + g, MIN_SPECIFIC_LIFT * g)
    out[..., 2] = lift - g
    if max_tilt is not None:
        horizontal = np.sqrt(out[..., 0] ** 2 + out[..., 1] ** 2)
        scale = np.minimum(1.0, lift * math.tan(max_tilt) / np.maximum(horizontal, 1e-300))
        out[..., :2] *= scale[..., None]
    return out


def accel_to_attitude_thrust(acc: np.ndarray, yaw: np.ndarray | float = 0.0, mass: float = 1.0,
                             g: float = GRAVITY, max_tilt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Geometric (Lee / Mellinger) converter: desired acceleration to ``R_d`` and collective thrust.

    ``F = m (a + g ẑ)``, ``b3 = F/‖F‖``, ``b1c = (cos ψ, sin ψ, 0)``, ``b2 = b3 × b1c / ‖·‖``,
    ``b1 = b2 × b3``, ``R_d = [b1 b2 b3]`` (columns), thrust ``‖F‖``. With ideal attitude tracking
    ``thrust · R_d ẑ / m - g ẑ`` reproduces ``acc`` (after :func:`limit_tilt`).

    Args:
        acc: ``(..., 3)`` desired acceleration (m/s², world ENU, gravity excluded).
        yaw: ``(...)`` desired heading ψ (rad, from +x toward +y), broadcast against ``acc[..., 0]``.
        mass: vehicle mass (kg).
        g: gravity (m/s²).
        max_tilt: tilt limit (rad) applied by :func:`limit_tilt`, or None.

    Returns:
        ``R_d`` ``(..., 3, 3)`` desired body-to-world rotation and ``thrust`` ``(...)`` collective thrust (N).
    """
    f = limit_tilt(acc, g, max_tilt)
    f[..., 2] += g
    norm = np.sqrt(np.einsum("...i,...i->...", f, f))
    rot = np.empty((*f.shape, 3))
    b1, b2, b3 = rot[..., 0], rot[..., 1], rot[..., 2]
    np.divide(f, norm[..., None], out=b3)
    c, s = np.cos(yaw), np.sin(yaw)
    b2[..., 0] = -b3[..., 2] * s  # b3 × (cos ψ, sin ψ, 0), normalised
    b2[..., 1] = b3[..., 2] * c
    b2[..., 2] = b3[..., 0] * s - b3[..., 1] * c
    b2 /= np.sqrt(np.einsum("...i,...i->...", b2, b2))[..., None]
    b1[..., 0] = b2[..., 1] * b3[..., 2] - b2[..., 2] * b3[..., 1]  # b2 × b3
    b1[..., 1] = b2[..., 2] * b3[..., 0] - b2[..., 0] * b3[..., 2]
    b1[..., 2] = b2[..., 0] * b3[..., 1] - b2[..., 1] * b3[..., 0]
    return rot, mass * norm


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
    c, s = np.cos(yaw), np.sin(yaw)
    ux_b = c * ux + s * uy
    uy_b = -s * ux + c * uy
    lift = np.asarray(g + az, dtype=float)
    specific = np.sqrt(ux_b**2 + uy_b**2 + lift**2)
    pitch = np.arcsin(ux_b / specific)
    roll = np.arctan2(-uy_b, lift)
    return roll, pitch, mass * specific


def paper_rotation(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray | float = 0.0) -> np.ndarray:
    """``(..., 3, 3)`` rotation ``Rz(ψ) Rx(φ) Ry(θ)`` of the paper's formula (angles in rad)."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (roll, pitch, yaw)))
    cf, sf, ct, st = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx_ry = np.empty((*roll.shape, 3, 3))
    rx_ry[..., 0, :] = np.stack([ct, np.zeros_like(ct), st], -1)
    rx_ry[..., 1, :] = np.stack([sf * st, cf, -sf * ct], -1)
    rx_ry[..., 2, :] = np.stack([-cf * st, sf, cf * ct], -1)
    cp, sp = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    rot = rx_ry.copy()
    rot[..., 0, :] = cp * rx_ry[..., 0, :] - sp * rx_ry[..., 1, :]
    rot[..., 1, :] = sp * rx_ry[..., 0, :] + cp * rx_ry[..., 1, :]
    return rot


def paper_accel_to_attitude_thrust(acc: np.ndarray, yaw: np.ndarray | float = 0.0, mass: float = 1.0,
                                   g: float = GRAVITY,
                                   max_tilt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The paper converter with the signature of :func:`accel_to_attitude_thrust` (same tilt limiting)."""
    a = limit_tilt(acc, g, max_tilt)
    roll, pitch, thrust = paper_attitude_thrust(a[..., 0], a[..., 1], a[..., 2], yaw, mass, g)
    return paper_rotation(roll, pitch, yaw), thrust


def vee(skew: np.ndarray) -> np.ndarray:
    """``(..., 3)`` vector of ``(..., 3, 3)`` skew-symmetric matrices."""
    return np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], axis=-1)


def attitude_error(rot_d: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``e_R = ½ vee(R_dᵀR - RᵀR_d)`` ``(..., 3)`` (rad-like; ≈ rotation vector for small errors)."""
    a = np.swapaxes(rot_d, -1, -2) @ rot
    return 0.5 * vee(a - np.swapaxes(a, -1, -2))


def gyroscopic(omega: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """``Ω × JΩ`` ``(..., 3)`` for body rates ``(..., 3)`` (rad/s) and ``(3, 3)`` inertia (kg m²)."""
    return np.cross(omega, omega @ inertia.T)


def attitude_moment(rot_d: np.ndarray, rot: np.ndarray, omega: np.ndarray, inertia: np.ndarray,
                    k_r: np.ndarray, k_omega: np.ndarray) -> np.ndarray:
    """Body moment ``M = -K_R e_R - K_Ω Ω + Ω × JΩ`` ``(..., 3)`` (N·m), desired rate Ω_d = 0.

    Args:
        rot_d, rot: ``(..., 3, 3)`` desired and current body-to-world rotations.
        omega: ``(..., 3)`` body angular velocity (rad/s).
        inertia: ``(3, 3)`` body inertia about the centre of mass (kg m²).
        k_r, k_omega: ``(3,)`` gains (N·m/rad, N·m·s/rad), e.g. from :func:`pd_gains`.
    """
    return -k_r * attitude_error(rot_d, rot) - k_omega * omega + gyroscopic(omega, inertia)


def collective_thrust(force_des: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``f = F_des · (R ẑ)`` ``(...)`` (N): the desired force projected on the current thrust axis."""
    return np.einsum("...i,...i->...", force_des, rot[..., :, 2])


def _fit(u: np.ndarray, d: np.ndarray, f_max: float) -> np.ndarray:
    """Largest ``s ∈ [0, 1]`` with ``0 ≤ u + s d ≤ f_max`` for every rotor (``u`` already inside)."""
    room = np.where(d > 0.0, f_max - u, u)
    ratio = np.maximum(room, 0.0) / np.maximum(np.abs(d), 1e-12)
    return np.minimum(1.0, ratio.min(axis=-1))


def mix(wrench: np.ndarray, allocation_inv: np.ndarray, f_max: float) -> np.ndarray:
    """Rotor thrusts ``(..., 4)`` in ``[0, f_max]`` for a wrench ``[f, Mx, My, Mz]`` ``(..., 4)``.

    Priority: collective thrust (clipped to what the rotors can give), then roll/pitch moments (scaled
    down together until every rotor fits), then yaw (scaled down likewise). Moment scaling keeps the total
    thrust, since the moment columns of ``allocation_inv`` sum to zero for a symmetric X frame.

    Args:
        wrench: ``(..., 4)`` collective thrust (N) and body moments (N·m).
        allocation_inv: ``(4, 4)`` inverse of :func:`allocation_matrix`.
        f_max: maximum thrust of one rotor (N).
    """
    share = allocation_inv[:, 0]
    f = np.clip(wrench[..., 0], 0.0, f_max / share.max())
    base = f[..., None] * share
    roll_pitch = wrench[..., 1:3] @ allocation_inv[:, 1:3].T
    u = base + _fit(base, roll_pitch, f_max)[..., None] * roll_pitch
    yaw = wrench[..., 3:4] * allocation_inv[:, 3]
    u = u + _fit(u, yaw, f_max)[..., None] * yaw
    return np.clip(u, 0.0, f_max)


def _quadratic_coefficients(inertia: np.ndarray) -> np.ndarray:
    """``(9, 3)`` coefficients of ``Ω × JΩ`` on the flattened outer product ``ΩΩᵀ`` (upper triangle used)."""
    e = np.eye(3)
    coef = np.zeros((3, 3, 3))
    for i in range(3):
        coef[i, i] = gyroscopic(e[i], inertia)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        coef[i, j] = gyroscopic(e[i] + e[j], inertia) - coef[i, i] - coef[j, j]
    return coef.reshape(9, 3)


class AttitudeMixer:
    """Fused batched attitude control + mixer: rotor thrust commands for ``n`` drones in one matmul.

    The moment and the unsaturated mixer are linear in the features
    ``[vec(R_dᵀR) (9), Ω (3), vec(ΩΩᵀ) (9), f (1)]`` with ``f = T (R_d ẑ)·(R ẑ) = T (R_dᵀR)_22`` (the
    desired force ``T R_d ẑ`` projected on the current thrust axis), so ``u = features @ G`` with a constant
    ``(22, 4)`` matrix; the rare saturated step falls back to :func:`mix`. Equal (to rounding) to
    ``mix([f, attitude_moment(...)], allocation_inv, f_max)``.

    Args:
        n: number of drones.
        inertia: ``(3, 3)`` body inertia about the centre of mass (kg m²).
        k_r, k_omega: ``(3,)`` attitude gains.
        allocation: ``(4, 4)`` matrix of :func:`allocation_matrix`.
        f_max: maximum thrust of one rotor (N).
    """

    def __init__(self, n: int, inertia: np.ndarray, k_r: np.ndarray, k_omega: np.ndarray,
                 allocation: np.ndarray, f_max: float) -> None:
        self.f_max = float(f_max)
        self.allocation_inv = np.linalg.inv(allocation)
        wrench = np.zeros((22, 4))  # features -> [f, Mx, My, Mz]
        for axis, (plus, minus) in enumerate(((7, 5), (2, 6), (3, 1))):  # e_R = ½ (A[p] - A[m]), flat A
            wrench[plus, 1 + axis] = -0.5 * k_r[axis]
            wrench[minus, 1 + axis] = 0.5 * k_r[axis]
        wrench[9:12, 1:4] = -np.diag(k_omega)
        wrench[12:21, 1:4] = _quadratic_coefficients(np.asarray(inertia, dtype=float))
        wrench[21, 0] = 1.0
        self._wrench = wrench
        self._gain = wrench @ self.allocation_inv.T
        self._features = x = np.zeros((n, 22))
        self._error = x[:, :9].reshape(n, 3, 3)  # strided views: the products are written in place
        self._outer = x[:, 12:21].reshape(n, 3, 3)
        if not (np.shares_memory(self._error, x) and np.shares_memory(self._outer, x)):
            raise RuntimeError("AttitudeMixer: feature buffers must be views of one array")

    def __call__(self, rot_d_t: np.ndarray, rot: np.ndarray, omega: np.ndarray, thrust: np.ndarray,
                 out: np.ndarray) -> np.ndarray:
        """Write rotor thrust commands into ``out`` ``(n, 4)`` (N) and return it.

        Args:
            rot_d_t: ``(n, 3, 3)`` transposed desired rotations ``R_dᵀ``.
            rot: ``(n, 3, 3)`` current body-to-world rotations.
            omega: ``(n, 3)`` body angular velocities (rad/s).
            thrust: ``(n,)`` desired collective thrust T along ``R_d ẑ`` (N).
            out: ``(n, 4)`` output buffer.
        """
        x = self._features
        np.matmul(rot_d_t, rot, out=self._error)
        x[:, 9:12] = omega
        np.einsum("ni,nj->nij", omega, omega, out=self._outer)  # ΩΩᵀ (2× faster than a broadcast here)
        np.multiply(x[:, 8], thrust, out=x[:, 21])
        np.matmul(x, self._gain, out=out)
        if out.min() < 0.0 or out.max() > self.f_max:
            out[:] = mix(x @ self._wrench, self.allocation_inv, self.f_max)
        return out

    def wrench(self) -> np.ndarray:
        """``(n, 4)`` ``[f, Mx, My, Mz]`` of the last call (N, N·m), for logging and tests."""
        return self._features @ self._wrench


def body_wrench_map(allocation: np.ndarray) -> np.ndarray:
    """``(4, 6)`` rotor thrusts -> body ``[force | moment]`` columns (flattened ``(3, 2)``)."""
    body_wrench = np.zeros((4, 3, 2))
    body_wrench[:, 2, 0] = 1.0
    body_wrench[:, :, 1] = allocation[1:].T
    return body_wrench.reshape(4, 6)


def physics_step(mixer: AttitudeMixer | None, rot_d_t: np.ndarray, rot: np.ndarray, omega: np.ndarray,
                 velocity: np.ndarray, thrust_des: np.ndarray, command: np.ndarray, thrust: np.ndarray,
                 gain: np.ndarray | None, alpha: float | np.ndarray, body_map: np.ndarray, drag: float,
                 external: np.ndarray | None) -> np.ndarray:
    """One physics step of the old numpy flight stack for ``n`` drones; returns their ``(n, 6)`` xfrc rows.

    ``command`` and ``thrust`` ``(n, 4)`` are updated in place; ``mixer`` None: rotor-thrust action (the
    commands are read). ``alpha`` is a float or ``(n, 1)``.
    """
    n = rot.shape[0]
    work = np.zeros((n, 4))
    wrench = np.zeros((n, 3, 2))
    wrench_flat = wrench.reshape(n, 6)
    xfrc = np.zeros((n, 2, 3))
    xfrc_columns = xfrc.transpose(0, 2, 1)
    force = xfrc[:, 0]
    if mixer is not None:
        mixer(rot_d_t, rot, omega, thrust_des, out=command)
        if gain is not None:
            command *= gain
    np.subtract(command, thrust, out=work)
    work *= alpha
    thrust += work
    np.matmul(thrust, body_map, out=wrench_flat)
    np.matmul(rot, wrench, out=xfrc_columns)
    if drag > 0.0:
        force += np.multiply(velocity, -drag)
    if external is not None:
        force += external
    return xfrc.reshape(n, 6)


def crash_flags(p: np.ndarray, v: np.ndarray, rot: np.ndarray, airborne: np.ndarray, min_height: float) -> np.ndarray:
    """The MuJoCo backend's old numpy crash test: ``(n,)`` bool, position or velocity ``(n, 3)`` not finite,
    upside down (``rot`` ``(n, 3, 3)``, R₂₂ < 0), or ``airborne`` and below ``min_height``."""
    finite = np.isfinite(p).all(axis=1) & np.isfinite(v).all(axis=1)
    return ~finite | (rot[:, 2, 2] < 0.0) | (airborne & (p[:, 2] < min_height))
