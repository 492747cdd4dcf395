"""Geometric attitude control on SO(3), altitude hold and the X-quadrotor mixer (SPEC §9.2).

Pure numpy, no simulator inside. World frame ENU, body frame FLU, rotations body-to-world ``(..., 3, 3)``,
angular velocity Ω in the body frame (rad/s), moments in N·m, thrusts in N.

Reference functions (over leading ``...`` dimensions):

    e_R = attitude_error(R_d, R)                  ½ vee(R_dᵀR - RᵀR_d)
    M = attitude_moment(R_d, R, omega, J, K_R, K_W)  -K_R e_R - K_Ω Ω + Ω × JΩ   (Ω_d = 0)
    f = collective_thrust(F_des, R)               F_des · (R ẑ)
    u = mix(wrench, allocation_inv, f_max)        [f, Mx, My, Mz] -> 4 rotor thrusts, saturated

and :class:`AttitudeMixer`, the same maths fused into one matrix product per physics step with
preallocated buffers (the MuJoCo backend's hot path); a test checks it against the reference functions.
"""

from __future__ import annotations

import numpy as np


def pd_gains(inertia_diag: np.ndarray, omega_n: np.ndarray | float,
             zeta: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Attitude gains from inertia: ``K_R = J ω_n²``, ``K_Ω = 2 ζ ω_n J`` (per body axis).

    Args:
        inertia_diag: ``(3,)`` principal moments of inertia (kg m²).
        omega_n: natural frequency per axis (rad/s), scalar or ``(3,)``.
        zeta: damping ratio per axis, scalar or ``(3,)``.

    Returns:
        ``K_R`` (N·m/rad) and ``K_Ω`` (N·m·s/rad), each ``(3,)``.
    """
    j = np.asarray(inertia_diag, dtype=float)
    w = np.broadcast_to(np.asarray(omega_n, dtype=float), j.shape)
    z = np.broadcast_to(np.asarray(zeta, dtype=float), j.shape)
    return j * w**2, 2.0 * z * w * j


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


def altitude_acceleration(z: np.ndarray, vz: np.ndarray, z_ref: np.ndarray, k_pz: float,
                          k_dz: float) -> np.ndarray:
    """Altitude-hold PD ``a_z = k_pz (z_ref - z) - k_dz v_z`` (m/s²) for ``(...)`` heights (m) and rates."""
    return k_pz * (z_ref - z) - k_dz * vz


def allocation_matrix(rotor_xy: np.ndarray, yaw_signs: np.ndarray, k_m: float) -> np.ndarray:
    """``(4, 4)`` map from rotor thrusts to ``[f, Mx, My, Mz]``: column i is ``[1, y_i, -x_i, s_i k_m]``.

    Args:
        rotor_xy: ``(4, 2)`` rotor positions relative to the centre of mass, body frame (m).
        yaw_signs: ``(4,)`` ±1, the yaw reaction of each rotor (diagonal rotors share a sign).
        k_m: yaw torque per unit thrust (m).
    """
    xy = np.asarray(rotor_xy, dtype=float)
    return np.stack([np.ones(4), xy[:, 1], -xy[:, 0], k_m * np.asarray(yaw_signs, dtype=float)])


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
