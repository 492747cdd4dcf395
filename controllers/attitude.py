"""Geometric attitude control on SO(3) and the X-quadrotor mixer (SPEC §9.2).

No simulator inside. World frame ENU, body frame FLU, rotations body-to-world ``(..., 3, 3)``, angular
velocity Ω in the body frame (rad/s), moments in N·m, thrusts in N. The maths is compiled once, in
:mod:`herdsim.controllers.flight_kernels`; these functions give it numpy shapes (over leading ``...``):

    e_R = attitude_error(R_d, R)                  ½ vee(R_dᵀR - RᵀR_d)
    M = attitude_moment(R_d, R, omega, J, K_R, K_W)  -K_R e_R - K_Ω Ω + Ω × JΩ   (Ω_d = 0)
    f = collective_thrust(F_des, R)               F_des · (R ẑ)
    u = mix(wrench, allocation_inv, f_max)        [f, Mx, My, Mz] -> 4 rotor thrusts, saturated

and :class:`AttitudeMixer` is the batched attitude control + mixer for ``n`` drones with preallocated
buffers. The MuJoCo backend calls the fused per-physics-step kernel (``flight_kernels.physics_step``)
directly.
"""

from __future__ import annotations

import math

import numpy as np

from herdsim.controllers import flight_kernels as kernels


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


def _rows(*values: tuple[np.ndarray, tuple[int, ...]]) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """``(value, tail)`` pairs broadcast over their leading shape and flattened to C-contiguous float
    ``(-1, prod(tail))`` arrays (rotations ``(..., 3, 3)`` -> ``(-1, 9)`` row-major); returns the shape too."""
    arrays = [(np.asarray(v, dtype=float), tail) for v, tail in values]
    shape = np.broadcast_shapes(*(a.shape[:a.ndim - len(tail)] for a, tail in arrays))
    size = math.prod(shape)
    return shape, [np.ascontiguousarray(np.broadcast_to(a, shape + tail)).reshape(size, math.prod(tail))
                   for a, tail in arrays]


def attitude_error(rot_d: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``e_R = ½ vee(R_dᵀR - RᵀR_d)`` ``(..., 3)`` (rad-like; ≈ rotation vector for small errors)."""
    shape, (rd, r) = _rows((rot_d, (3, 3)), (rot, (3, 3)))
    rd_t = np.ascontiguousarray(rd.reshape(-1, 3, 3).transpose(0, 2, 1)).reshape(-1, 9)
    out = np.empty((len(r), 3))
    kernels.attitude_errors(rd_t, r, out)
    return out.reshape(*shape, 3)


def attitude_moment(rot_d: np.ndarray, rot: np.ndarray, omega: np.ndarray, inertia: np.ndarray,
                    k_r: np.ndarray, k_omega: np.ndarray) -> np.ndarray:
    """Body moment ``M = -K_R e_R - K_Ω Ω + Ω × JΩ`` ``(..., 3)`` (N·m), desired rate Ω_d = 0.

    Args:
        rot_d, rot: ``(..., 3, 3)`` desired and current body-to-world rotations.
        omega: ``(..., 3)`` body angular velocity (rad/s).
        inertia: ``(3, 3)`` body inertia about the centre of mass (kg m²).
        k_r, k_omega: ``(3,)`` gains (N·m/rad, N·m·s/rad), e.g. from :func:`pd_gains`.
    """
    shape, (rd, r, w) = _rows((rot_d, (3, 3)), (rot, (3, 3)), (omega, (3,)))
    rd_t = np.ascontiguousarray(rd.reshape(-1, 3, 3).transpose(0, 2, 1)).reshape(-1, 9)
    p = kernels.pack_params(inertia, k_r, k_omega, None, 1.0, allocation_inv=np.eye(4))
    out = np.empty((len(r), 4))
    kernels.attitude_wrench(rd_t, r, w, np.zeros(len(r)), p, out)
    return out[:, 1:].reshape(*shape, 3)


def collective_thrust(force_des: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """``f = F_des · (R ẑ)`` ``(...)`` (N): the desired force projected on the current thrust axis."""
    return np.einsum("...i,...i->...", force_des, rot[..., :, 2])


def allocation_matrix(rotor_xy: np.ndarray, yaw_signs: np.ndarray, k_m: float) -> np.ndarray:
    """``(4, 4)`` map from rotor thrusts to ``[f, Mx, My, Mz]``: column i is ``[1, y_i, -x_i, s_i k_m]``.

    Args:
        rotor_xy: ``(4, 2)`` rotor positions relative to the centre of mass, body frame (m).
        yaw_signs: ``(4,)`` ±1, the yaw reaction of each rotor (diagonal rotors share a sign).
        k_m: yaw torque per unit thrust (m).
    """
    xy = np.asarray(rotor_xy, dtype=float)
    return np.stack([np.ones(4), xy[:, 1], -xy[:, 0], k_m * np.asarray(yaw_signs, dtype=float)])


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
    shape, (w,) = _rows((wrench, (4,)))
    p = kernels.pack_params(None, 0.0, 0.0, None, f_max, allocation_inv=allocation_inv)
    out = np.empty((len(w), 4))
    kernels.mix_rows(w, p, out)
    return out.reshape(*shape, 4)


class AttitudeMixer:
    """Batched attitude control + mixer: rotor thrust commands for ``n`` drones in one kernel call.

    Equal to ``mix([f, attitude_moment(...)], allocation_inv, f_max)`` with ``f = T (R_d ẑ)·(R ẑ)`` (the
    desired force ``T R_d ẑ`` projected on the current thrust axis).

    Args:
        n: number of drones.
        inertia: ``(3, 3)`` body inertia about the centre of mass (kg m²).
        k_r, k_omega: ``(3,)`` attitude gains.
        allocation: ``(4, 4)`` matrix of :func:`allocation_matrix`.
        f_max: maximum thrust of one rotor (N).
    """

    def __init__(self, n: int, inertia: np.ndarray, k_r: np.ndarray, k_omega: np.ndarray,
                 allocation: np.ndarray, f_max: float) -> None:
        self.n = n
        self.f_max = float(f_max)
        self.allocation_inv = np.linalg.inv(allocation)
        self.params = kernels.pack_params(inertia, k_r, k_omega, allocation, f_max, self.allocation_inv)
        """Packed constants of :func:`herdsim.controllers.flight_kernels.pack_params`."""
        self._wrench = np.zeros((n, 4))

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
        n = self.n
        kernels.attitude_mix(np.ascontiguousarray(rot_d_t, dtype=float).reshape(n, 9),
                             np.ascontiguousarray(rot, dtype=float).reshape(n, 9),
                             np.ascontiguousarray(omega, dtype=float),
                             np.ascontiguousarray(np.broadcast_to(thrust, (n,)), dtype=float), self.params,
                             self._wrench, out)
        return out

    def wrench(self) -> np.ndarray:
        """``(n, 4)`` ``[f, Mx, My, Mz]`` of the last call (N, N·m), for logging and tests."""
        return self._wrench.copy()
