"""Compiled kernels of the quadrotor flight stack (numba, nopython, ``cache=True``; SPEC §9).

One implementation of the low-level flight maths, over flat drone arrays ``(n_total, ...)``: every drone
of every world that shares one MuJoCo model, each found through precomputed index arrays. Rotations are
stored row-major as ``(n, 9)`` (MuJoCo's ``xmat`` layout). No Python objects, no allocation in the loops.

Per control step (swarm-law rate):

    altitude_hold_convert(qpos, qvel, qpos_adr, dof_adr, acc_xy, z_ref, yaw, mass, k_pz, k_dz, g, tan_tilt, mode,
                          rot_d_t, thrust_des)
        altitude PD a_z = k_pz (z_ref - z) - k_dz v_z, then the converter (acceleration -> R_dᵀ, thrust T)
    save_step_start(qpos, qvel, thrust, command, qpos0, qvel0, thrust0, command0, qpos_adr, dof_adr, horizon)
        the state a diverging step restores, and the lowest drone height ahead (floor contacts on or off)

Per physics step (the 200 Hz attitude loop), one call for all drones:

    physics_step(xmat, qvel, xfrc, body_ids, dof_adr, rot_d_t, thrust_des, command, thrust, rotor_gain,
                 alpha, external, params, attitude, drag, use_external)
        SO(3) attitude control -> mixer with thrust priority -> rotor gains (cut motors, thrust errors) ->
        first-order motor lag -> body wrench rotated to the world -> ``xfrc_applied`` rows (+ drag, wind)

The public numpy-shaped functions of :mod:`herdsim.controllers.converter` and
:mod:`herdsim.controllers.attitude` call the row kernels below (``convert``, ``attitude_wrench``,
``mix_rows``, ...), so every formula exists once. ``params`` is the packed constant vector of
:func:`pack_params`.

Compilation: numba caches the machine code next to this file (``__pycache__``) or, where that directory
is not writable (a read-only install), in its user-wide cache directory (``NUMBA_CACHE_DIR`` overrides
both). :func:`warm_up` compiles (or loads) the flight kernels and says so through a callback when that
has to compile from scratch.
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Callable

import llvmlite.ir
import numba
import numba.extending
import numpy as np

GEOMETRIC = 0
"""``mode`` of the converter kernels: the Lee / Mellinger construction (``FlightConfig.converter = 'geometric'``)."""
PAPER = 1
"""``mode`` of the converter kernels: the paper's §5.3 roll/pitch/thrust formula in ENU (``'paper'``)."""
MODES = {"geometric": GEOMETRIC, "paper": PAPER}

MIN_SPECIFIC_LIFT = 0.05
"""Floor on the vertical specific force ``a_z + g`` as a fraction of g: keeps ``b3`` upward (no flips)."""

# Layout of the packed constants (pack_params).
P_INERTIA = 0  # (3, 3) body inertia, row-major
P_K_R = 9  # (3,) attitude gains K_R
P_K_OMEGA = 12  # (3,) rate gains K_Ω
P_INV = 15  # (4, 4) inverse allocation, row-major
P_MOMENT = 31  # (3, 4) rotor thrusts -> body moments [Mx, My, Mz] (allocation rows 1..3), row-major
P_F_MAX = 43  # maximum thrust of one rotor (N)
P_F_CAP = 44  # largest collective thrust with every rotor inside [0, f_max]: f_max / max(inv[:, 0])
N_PARAMS = 45

# error_model="numpy": IEEE division (inf, nan) as in numpy, no zero checks; "contract" only lets LLVM fuse a
# multiply and an add (FMA): no reassociation, no assumption about inf or nan.
jit = numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})


def pack_params(inertia: np.ndarray | None, k_r: np.ndarray | float, k_omega: np.ndarray | float,
                allocation: np.ndarray | None, f_max: float, allocation_inv: np.ndarray | None = None) -> np.ndarray:
    """``(N_PARAMS,)`` constants of the attitude loop and mixer, in the layout the kernels read.

    Args:
        inertia: ``(3, 3)`` body inertia about the centre of mass (kg m²); None: zero (mixer-only use).
        k_r, k_omega: ``(3,)`` or scalar attitude gains (N·m/rad, N·m·s/rad).
        allocation: ``(4, 4)`` rotor thrusts -> ``[f, Mx, My, Mz]`` (``attitude.allocation_matrix``); None:
            mixer-only use (then ``allocation_inv`` is required).
        f_max: maximum thrust of one rotor (N).
        allocation_inv: its inverse (default: computed).
    """
    if allocation_inv is None:
        allocation_inv = np.linalg.inv(allocation)
    inv = np.asarray(allocation_inv, dtype=float)
    p = np.zeros(N_PARAMS)
    if inertia is not None:
        p[P_INERTIA:P_INERTIA + 9] = np.asarray(inertia, dtype=float).reshape(9)
    p[P_K_R:P_K_R + 3] = np.broadcast_to(np.asarray(k_r, dtype=float), (3,))
    p[P_K_OMEGA:P_K_OMEGA + 3] = np.broadcast_to(np.asarray(k_omega, dtype=float), (3,))
    p[P_INV:P_INV + 16] = inv.reshape(16)
    if allocation is not None:
        p[P_MOMENT:P_MOMENT + 12] = np.asarray(allocation, dtype=float)[1:].reshape(12)
    p[P_F_MAX] = float(f_max)
    p[P_F_CAP] = float(f_max) / inv[:, 0].max()
    return p


def tilt_tangent(max_tilt: float | None) -> float:
    """``tan(max_tilt)`` as the kernels take it; ``inf`` (no limit) for None."""
    return math.inf if max_tilt is None else math.tan(max_tilt)


# --- converter ------------------------------------------------------------------------------------------
@jit
def limit_tilt_row(ax, ay, az, g, tan_tilt):
    """Floor ``a_z + g`` at ``MIN_SPECIFIC_LIFT g`` and scale ``(a_x, a_y)`` to the tilt limit (inf: none)."""
    lift = max(az + g, MIN_SPECIFIC_LIFT * g)
    horizontal = math.sqrt(ax * ax + ay * ay)
    scale = min(1.0, lift * tan_tilt / max(horizontal, 1e-300))
    return ax * scale, ay * scale, lift - g


@jit
def paper_angles_row(ux, uy, az, yaw, g):
    """Roll φ, pitch θ and specific thrust of the paper's formula (SPEC §9.1) for one acceleration."""
    c, s = math.cos(yaw), math.sin(yaw)
    ux_b = c * ux + s * uy
    uy_b = -s * ux + c * uy
    lift = g + az
    specific = math.sqrt(ux_b * ux_b + uy_b * uy_b + lift * lift)
    return math.atan2(-uy_b, lift), math.asin(ux_b / specific), specific


@jit
def paper_rotation_row(roll, pitch, yaw, out, k):
    """Write ``Rz(ψ) Rx(φ) Ry(θ)`` row-major into ``out[k, 0:9]``."""
    cf, sf, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    r00, r01, r02 = ct, 0.0, st
    r10, r11, r12 = sf * st, cf, -sf * ct
    out[k, 0] = cp * r00 - sp * r10
    out[k, 1] = cp * r01 - sp * r11
    out[k, 2] = cp * r02 - sp * r12
    out[k, 3] = sp * r00 + cp * r10
    out[k, 4] = sp * r01 + cp * r11
    out[k, 5] = sp * r02 + cp * r12
    out[k, 6] = -cf * st
    out[k, 7] = sf
    out[k, 8] = cf * ct


@jit
def convert_row(ax, ay, az, yaw, mass, g, tan_tilt, mode, out, k, transpose):
    """Desired acceleration (gravity excluded, world ENU) -> ``R_d`` into ``out[k]`` (row-major; ``R_dᵀ`` if
    ``transpose``); returns the collective thrust (N). ``mode`` is GEOMETRIC or PAPER."""
    ax, ay, az = limit_tilt_row(ax, ay, az, g, tan_tilt)
    if mode == PAPER:
        roll, pitch, specific = paper_angles_row(ax, ay, az, yaw, g)
        paper_rotation_row(roll, pitch, yaw, out, k)
        if transpose:
            for i in range(3):
                for j in range(i + 1, 3):
                    a, b = out[k, 3 * i + j], out[k, 3 * j + i]
                    out[k, 3 * i + j], out[k, 3 * j + i] = b, a
        return mass * specific
    fz = az + g
    norm = math.sqrt(ax * ax + ay * ay + fz * fz)
    b3x, b3y, b3z = ax / norm, ay / norm, fz / norm
    c, s = math.cos(yaw), math.sin(yaw)
    b2x, b2y, b2z = -b3z * s, b3z * c, b3x * s - b3y * c  # b3 × (cos ψ, sin ψ, 0), normalised
    n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
    b1x = b2y * b3z - b2z * b3y  # b2 × b3
    b1y = b2z * b3x - b2x * b3z
    b1z = b2x * b3y - b2y * b3x
    if transpose:  # rows of R_dᵀ are the columns b1, b2, b3
        out[k, 0], out[k, 1], out[k, 2] = b1x, b1y, b1z
        out[k, 3], out[k, 4], out[k, 5] = b2x, b2y, b2z
        out[k, 6], out[k, 7], out[k, 8] = b3x, b3y, b3z
    else:
        out[k, 0], out[k, 1], out[k, 2] = b1x, b2x, b3x
        out[k, 3], out[k, 4], out[k, 5] = b1y, b2y, b3y
        out[k, 6], out[k, 7], out[k, 8] = b1z, b2z, b3z
    return mass * norm


@jit
def convert(acc, yaw, mass, g, tan_tilt, mode, rot_out, thrust_out):
    """Converter over ``n`` accelerations ``(n, 3)``, headings ``(n,)``, masses ``(n,)``: ``R_d`` -> ``rot_out``
    ``(n, 9)``, thrust -> ``thrust_out`` ``(n,)``."""
    for k in range(acc.shape[0]):
        thrust_out[k] = convert_row(acc[k, 0], acc[k, 1], acc[k, 2], yaw[k], mass[k], g, tan_tilt, mode,
                                    rot_out, k, False)


@jit
def limit_tilt(acc, g, tan_tilt, out):
    """:func:`limit_tilt_row` over ``(n, 3)`` accelerations into ``out`` ``(n, 3)``."""
    for k in range(acc.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = limit_tilt_row(acc[k, 0], acc[k, 1], acc[k, 2], g, tan_tilt)


@jit
def paper_angles(ux, uy, az, yaw, g, roll, pitch, specific):
    """:func:`paper_angles_row` over ``(n,)`` inputs into ``roll``, ``pitch``, ``specific`` ``(n,)``."""
    for k in range(ux.shape[0]):
        roll[k], pitch[k], specific[k] = paper_angles_row(ux[k], uy[k], az[k], yaw[k], g)


@jit
def paper_rotation(roll, pitch, yaw, out):
    """:func:`paper_rotation_row` over ``(n,)`` angles into ``out`` ``(n, 9)``."""
    for k in range(roll.shape[0]):
        paper_rotation_row(roll[k], pitch[k], yaw[k], out, k)


@jit
def altitude_hold_convert(qpos, qvel, qpos_adr, dof_adr, acc_xy, z_ref, yaw, mass, k_pz, k_dz, g, tan_tilt, mode,
                          rot_d_t, thrust_des):
    """One control step of the acceleration action for ``n`` drones: altitude PD and the converter.

    Args:
        qpos, qvel: MuJoCo's ``data.qpos`` ``(nq,)`` and ``data.qvel`` ``(nv,)``.
        qpos_adr, dof_adr: ``(n,)`` each drone's free-joint qpos and dof addresses.
        acc_xy: ``(n, 2)`` desired horizontal accelerations (m/s², world).
        z_ref, yaw: ``(n,)`` altitude references (m) and headings (rad).
        mass: ``(n,)`` nominal masses (kg).
        k_pz, k_dz: altitude-hold gains; g: gravity; tan_tilt: tangent of the tilt limit; mode: converter.
        rot_d_t: ``(n, 9)`` output, ``R_dᵀ`` row-major; thrust_des: ``(n,)`` output, collective thrust (N).
    """
    for k in range(acc_xy.shape[0]):
        az = k_pz * (z_ref[k] - qpos[qpos_adr[k] + 2]) - k_dz * qvel[dof_adr[k] + 2]
        thrust_des[k] = convert_row(acc_xy[k, 0], acc_xy[k, 1], az, yaw[k], mass[k], g, tan_tilt, mode,
                                    rot_d_t, k, True)


@jit
def lowest_ahead(qpos, qvel, qpos_adr, dof_adr, horizon):
    """Lowest drone height ``horizon`` s ahead, bounded below: ``min z + min(min v_z, 0) · horizon`` (m)."""
    z_min, vz_min = math.inf, 0.0
    for k in range(qpos_adr.shape[0]):
        z_min = min(z_min, qpos[qpos_adr[k] + 2])
        vz_min = min(vz_min, qvel[dof_adr[k] + 2])
    return z_min + vz_min * horizon


@jit
def save_step_start(qpos, qvel, thrust, command, qpos0, qvel0, thrust0, command0, qpos_adr, dof_adr, horizon):
    """Copy the state a control step may have to restore (``qpos``, ``qvel``, rotor thrusts and commands into
    the ``...0`` buffers) and return :func:`lowest_ahead` (one call where five were)."""
    for i in range(qpos.shape[0]):  # explicit loops: slice assignment costs ~5 s of compilation
        qpos0[i] = qpos[i]
    for i in range(qvel.shape[0]):
        qvel0[i] = qvel[i]
    for k in range(thrust.shape[0]):
        for i in range(4):
            thrust0[k, i] = thrust[k, i]
            command0[k, i] = command[k, i]
    return lowest_ahead(qpos, qvel, qpos_adr, dof_adr, horizon)


@jit
def all_finite(values):
    """True if every entry of the float array ``values`` (any shape, ndim ≥ 1) is finite: the input check of
    each control step's commands (a numpy reduction costs several times the call)."""
    for x in values.flat:  # noqa: SIM110 (a loop: numba does not compile all() over a generator)
        if not math.isfinite(x):
            return False
    return True


@jit
def crash_flags(qpos, qvel, xmat, qpos_adr, dof_adr, body_adr, airborne, min_height, out):
    """``out`` ``(n,)`` bool: drones whose position or velocity is not finite, that are upside down (R₂₂ < 0), or
    that have been airborne (``airborne`` ``(n,)`` bool) and are below ``min_height`` (m) now.

    Args:
        qpos, qvel: MuJoCo's ``data.qpos``, ``data.qvel``; xmat: ``data.xmat`` ``(nbody, 9)``.
        qpos_adr, dof_adr, body_adr: ``(n,)`` each drone's free-joint qpos and dof addresses and body id.
    """
    for k in range(qpos_adr.shape[0]):
        a, v = qpos_adr[k], dof_adr[k]
        finite = True
        for c in range(3):
            finite = finite and math.isfinite(qpos[a + c]) and math.isfinite(qvel[v + c])
        out[k] = (not finite) or xmat[body_adr[k], 8] < 0.0 or (airborne[k] and qpos[a + 2] < min_height)


# --- attitude control and mixer -------------------------------------------------------------------------
@jit
def error_row(rdt, k, r, b):
    """``e_R = ½ vee(A - Aᵀ)`` with ``A = R_dᵀR``, and ``A_22 = (R_d ẑ)·(R ẑ)``, for the row-major ``R_dᵀ``
    ``rdt[k, 0:9]`` and ``R`` ``r[b, 0:9]`` (array and row, not views: no reference counting per drone)."""
    a01 = rdt[k, 0] * r[b, 1] + rdt[k, 1] * r[b, 4] + rdt[k, 2] * r[b, 7]
    a02 = rdt[k, 0] * r[b, 2] + rdt[k, 1] * r[b, 5] + rdt[k, 2] * r[b, 8]
    a10 = rdt[k, 3] * r[b, 0] + rdt[k, 4] * r[b, 3] + rdt[k, 5] * r[b, 6]
    a12 = rdt[k, 3] * r[b, 2] + rdt[k, 4] * r[b, 5] + rdt[k, 5] * r[b, 8]
    a20 = rdt[k, 6] * r[b, 0] + rdt[k, 7] * r[b, 3] + rdt[k, 8] * r[b, 6]
    a21 = rdt[k, 6] * r[b, 1] + rdt[k, 7] * r[b, 4] + rdt[k, 8] * r[b, 7]
    a22 = rdt[k, 6] * r[b, 2] + rdt[k, 7] * r[b, 5] + rdt[k, 8] * r[b, 8]
    return 0.5 * (a21 - a12), 0.5 * (a02 - a20), 0.5 * (a10 - a01), a22


@jit
def wrench_row(rdt, k, r, b, wx, wy, wz, t, p):
    """``[f, Mx, My, Mz]`` of one drone: ``f = T (R_dᵀR)_22``, ``M = -K_R e_R - K_Ω Ω + Ω × JΩ`` (Ω_d = 0).

    ``rdt[k]`` and ``r[b]`` are the ``(9,)`` row-major ``R_dᵀ`` and ``R``; ``(wx, wy, wz)`` the body rates
    (rad/s); ``t`` the desired collective thrust along ``R_d ẑ`` (N), so ``f`` is the desired force projected
    on the current thrust axis; ``p`` the packed constants.
    """
    ex, ey, ez, a22 = error_row(rdt, k, r, b)
    jx = p[P_INERTIA + 0] * wx + p[P_INERTIA + 1] * wy + p[P_INERTIA + 2] * wz
    jy = p[P_INERTIA + 3] * wx + p[P_INERTIA + 4] * wy + p[P_INERTIA + 5] * wz
    jz = p[P_INERTIA + 6] * wx + p[P_INERTIA + 7] * wy + p[P_INERTIA + 8] * wz
    mx = -p[P_K_R + 0] * ex - p[P_K_OMEGA + 0] * wx + (wy * jz - wz * jy)
    my = -p[P_K_R + 1] * ey - p[P_K_OMEGA + 1] * wy + (wz * jx - wx * jz)
    mz = -p[P_K_R + 2] * ez - p[P_K_OMEGA + 2] * wz + (wx * jy - wy * jx)
    return t * a22, mx, my, mz


@jit
def _fit(u0, u1, u2, u3, d0, d1, d2, d3, f_max):
    """Largest ``s ∈ [0, 1]`` with ``0 ≤ u + s d ≤ f_max`` for the four rotors (``u`` already inside)."""
    v0, v1, v2, v3 = u0 + d0, u1 + d1, u2 + d2, u3 + d3
    if (0.0 <= v0 <= f_max and 0.0 <= v1 <= f_max and 0.0 <= v2 <= f_max and 0.0 <= v3 <= f_max):
        return 1.0  # all inside (the common case): no divisions
    s = 1.0
    for u, d in ((u0, d0), (u1, d1), (u2, d2), (u3, d3)):
        room = f_max - u if d > 0.0 else u
        s = min(s, max(room, 0.0) / max(abs(d), 1e-12))
    return s


@jit
def mix_row(f, mx, my, mz, p, out, k):
    """Rotor thrusts ``out[k, 0:4]`` in ``[0, f_max]`` for the wrench ``[f, Mx, My, Mz]``.

    Priority: collective thrust (clipped to what the rotors can give), then roll/pitch moments (scaled
    down together until every rotor fits), then yaw (scaled down likewise).
    """
    f_max = p[P_F_MAX]
    f = min(max(f, 0.0), p[P_F_CAP])
    i = P_INV
    b0, b1, b2, b3 = f * p[i], f * p[i + 4], f * p[i + 8], f * p[i + 12]
    r0 = mx * p[i + 1] + my * p[i + 2]
    r1 = mx * p[i + 5] + my * p[i + 6]
    r2 = mx * p[i + 9] + my * p[i + 10]
    r3 = mx * p[i + 13] + my * p[i + 14]
    s = _fit(b0, b1, b2, b3, r0, r1, r2, r3, f_max)
    u0, u1, u2, u3 = b0 + s * r0, b1 + s * r1, b2 + s * r2, b3 + s * r3
    y0, y1, y2, y3 = mz * p[i + 3], mz * p[i + 7], mz * p[i + 11], mz * p[i + 15]
    s = _fit(u0, u1, u2, u3, y0, y1, y2, y3, f_max)
    out[k, 0] = min(max(u0 + s * y0, 0.0), f_max)
    out[k, 1] = min(max(u1 + s * y1, 0.0), f_max)
    out[k, 2] = min(max(u2 + s * y2, 0.0), f_max)
    out[k, 3] = min(max(u3 + s * y3, 0.0), f_max)


@jit
def attitude_wrench(rot_d_t, rot, omega, thrust, p, out):
    """``[f, Mx, My, Mz]`` ``(n, 4)`` into ``out`` for ``(n, 9)`` ``R_dᵀ`` and ``R``, ``(n, 3)`` Ω, ``(n,)`` T."""
    for k in range(rot.shape[0]):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = wrench_row(rot_d_t, k, rot, k, omega[k, 0], omega[k, 1],
                                                                omega[k, 2], thrust[k], p)


@jit
def attitude_errors(rot_d_t, rot, out):
    """:func:`error_row`'s ``e_R`` ``(n, 3)`` into ``out`` for ``(n, 9)`` ``R_dᵀ`` and ``R``."""
    for k in range(rot.shape[0]):
        out[k, 0], out[k, 1], out[k, 2], _ = error_row(rot_d_t, k, rot, k)


@jit
def mix_rows(wrench, p, out):
    """:func:`mix_row` over ``(n, 4)`` wrenches into ``out`` ``(n, 4)``."""
    for k in range(wrench.shape[0]):
        mix_row(wrench[k, 0], wrench[k, 1], wrench[k, 2], wrench[k, 3], p, out, k)


@jit
def attitude_mix(rot_d_t, rot, omega, thrust, p, wrench, out):
    """Attitude control and mixer for ``n`` drones: wrench ``(n, 4)`` and rotor commands ``out`` ``(n, 4)``."""
    for k in range(rot.shape[0]):
        f, mx, my, mz = wrench_row(rot_d_t, k, rot, k, omega[k, 0], omega[k, 1], omega[k, 2], thrust[k], p)
        wrench[k, 0], wrench[k, 1], wrench[k, 2], wrench[k, 3] = f, mx, my, mz
        mix_row(f, mx, my, mz, p, out, k)


# --- the physics step -----------------------------------------------------------------------------------
@jit
def physics_step(xmat, qvel, xfrc, body_ids, dof_adr, rot_d_t, thrust_des, command, thrust, rotor_gain, alpha,
                 external, p, attitude, drag, use_external):
    """One physics step of the flight stack for ``n`` drones; writes their rows of ``xfrc_applied``.

    ``[attitude control + mixer -> × rotor gain ->]`` motor lag ``f += α (f_cmd - f)`` -> body wrench
    ``[Σf ẑ, allocation[1:] f]`` rotated by R to the world -> ``xfrc[b] = [force - c v + external, torque]``.

    Args:
        xmat: MuJoCo ``data.xmat`` ``(nbody, 9)`` (R of each body, refreshed after every integration).
        qvel: ``data.qvel`` ``(nv,)``: a drone's linear velocity (world) at ``dof_adr``, Ω (body) after it.
        xfrc: ``data.xfrc_applied`` ``(nbody, 6)``, written for the drones' bodies only.
        body_ids, dof_adr: ``(n,)`` int64 body ids and free-joint dof addresses.
        rot_d_t: ``(n, 9)`` ``R_dᵀ`` row-major; thrust_des: ``(n,)`` collective thrust T along ``R_d ẑ`` (N).
        command: ``(n, 4)`` rotor commands (N): written when ``attitude``, else read (already gained).
        thrust: ``(n, 4)`` lagged rotor thrusts (N), updated in place.
        rotor_gain: ``(n, 4)`` thrust over command (vehicle thrust errors; 0 for cut motors).
        alpha: ``(n,)`` motor-lag factors ``1 - exp(-dt/τ)``.
        external: ``(n, 3)`` world forces added when ``use_external`` (N).
        p: packed constants (:func:`pack_params`); drag: linear drag coefficient c (N·s/m).
    """
    for k in range(body_ids.shape[0]):
        b, v = body_ids[k], dof_adr[k]
        if attitude:
            f, mx, my, mz = wrench_row(rot_d_t, k, xmat, b, qvel[v + 3], qvel[v + 4], qvel[v + 5], thrust_des[k], p)
            mix_row(f, mx, my, mz, p, command, k)
            for i in range(4):
                command[k, i] *= rotor_gain[k, i]
        a = alpha[k]
        for i in range(4):
            thrust[k, i] += a * (command[k, i] - thrust[k, i])
        f0, f1, f2, f3 = thrust[k, 0], thrust[k, 1], thrust[k, 2], thrust[k, 3]
        total = f0 + f1 + f2 + f3
        q = P_MOMENT
        mx = p[q] * f0 + p[q + 1] * f1 + p[q + 2] * f2 + p[q + 3] * f3
        my = p[q + 4] * f0 + p[q + 5] * f1 + p[q + 6] * f2 + p[q + 7] * f3
        mz = p[q + 8] * f0 + p[q + 9] * f1 + p[q + 10] * f2 + p[q + 11] * f3
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = (xmat[b, 0], xmat[b, 1], xmat[b, 2], xmat[b, 3], xmat[b, 4],
                                              xmat[b, 5], xmat[b, 6], xmat[b, 7], xmat[b, 8])
        fx, fy, fz = r2 * total, r5 * total, r8 * total
        if drag > 0.0:
            fx -= drag * qvel[v]
            fy -= drag * qvel[v + 1]
            fz -= drag * qvel[v + 2]
        if use_external:
            fx += external[k, 0]
            fy += external[k, 1]
            fz += external[k, 2]
        xfrc[b, 0], xfrc[b, 1], xfrc[b, 2] = fx, fy, fz
        xfrc[b, 3] = r0 * mx + r1 * my + r2 * mz
        xfrc[b, 4] = r3 * mx + r4 * my + r5 * mz
        xfrc[b, 5] = r6 * mx + r7 * my + r8 * mz


@numba.extending.intrinsic
def _call_model_data(typingctx, function, model, data):
    """Call the C function ``void f(const mjModel*, mjData*)`` at address ``function`` with ``(model, data)``
    (integer addresses). Passing the address as an integer, not a ctypes function, spares each kernel call
    the ctypes unboxing (two ``ctypes.cast`` per call: 4 % of a hovering control step at N = 50)."""
    sig = numba.types.void(numba.types.intp, numba.types.intp, numba.types.intp)

    def codegen(context, builder, signature, args):
        address, model_address, data_address = args
        word = context.get_value_type(numba.types.intp)
        pointer = builder.inttoptr(address, llvmlite.ir.FunctionType(llvmlite.ir.VoidType(), [word, word]).as_pointer())
        builder.call(pointer, [model_address, data_address])
        return context.get_dummy_value()

    return sig, codegen


@jit
def physics_substeps(integrate, refresh, model, data, substeps, xmat, qvel, xfrc, body_ids, dof_adr, rot_d_t,
                     thrust_des, command, thrust, rotor_gain, alpha, external, p, attitude, drag, use_external):
    """``substeps`` physics steps of one control step in one call: :func:`physics_step`, then MuJoCo's
    ``integrate(model, data)`` and ``refresh(model, data)`` (``mj_step2`` and ``mj_step1``; RK4: ``mj_step`` and
    ``mj_kinematics``): the addresses (ints) of C functions of the MuJoCo library, called with the addresses of
    ``mjModel`` and ``mjData`` (:func:`c_function_address`). The other arguments are :func:`physics_step`'s;
    ``xmat``, ``qvel`` and ``xfrc`` view that ``mjData``."""
    for _ in range(substeps):
        physics_step(xmat, qvel, xfrc, body_ids, dof_adr, rot_d_t, thrust_des, command, thrust, rotor_gain, alpha,
                     external, p, attitude, drag, use_external)
        _call_model_data(integrate, model, data)
        _call_model_data(refresh, model, data)


def c_function_address(function: ctypes._CFuncPtr) -> int:
    """The address of a ctypes C function as :func:`physics_substeps` takes it (valid while its library is
    loaded: ``quadrotor.mujoco_c_functions`` keeps MuJoCo's)."""
    return ctypes.cast(function, ctypes.c_void_p).value

FLIGHT_KERNELS = (altitude_hold_convert, lowest_ahead, save_step_start, physics_step, crash_flags, physics_substeps,
                  all_finite)
"""The kernels a flight calls every step (compiled or loaded by :func:`warm_up`)."""


def cached_on_disk(kernel: numba.core.registry.CPUDispatcher) -> bool:
    """True when numba's cache holds machine code for ``kernel``'s current source (private numba API; False
    when it cannot tell)."""
    try:
        return bool(kernel._cache._cache_file._load_index())  # {} when absent or stale (source changed)
    except (AttributeError, OSError, EOFError, ValueError, TypeError):
        return False


def warm_up(say: Callable[[str], None] | None = None) -> float:
    """Compile (or load from the cache) the flight kernels with a one-drone call of each; return seconds.

    ``say`` gets one line before any compilation from scratch ("compiling the flight kernels ...") so that a
    cold start (empty cache, ~seconds) is visible in progress output; a warm start is silent.
    """
    start = time.perf_counter()
    if say is not None and not all(kernel.signatures or cached_on_disk(kernel) for kernel in FLIGHT_KERNELS):
        say("compiling the flight kernels (numba, first run only; cached afterwards) ...")
    one = np.zeros(1, dtype=np.int64)
    rot = np.eye(3).reshape(1, 9)
    p = np.zeros(N_PARAMS)
    altitude_hold_convert(np.zeros(7), np.zeros(6), one, one, np.zeros((1, 2)), np.zeros(1), np.zeros(1), np.ones(1),
                          1.0, 1.0, 9.81, 1.0, GEOMETRIC, rot.copy(), np.zeros(1))
    lowest_ahead(np.zeros(7), np.zeros(6), one, one, 1.0)
    save_step_start(np.zeros(7), np.zeros(6), np.zeros((1, 4)), np.zeros((1, 4)), np.zeros(7), np.zeros(6),
                    np.zeros((1, 4)), np.zeros((1, 4)), one, one, 1.0)
    physics_step(rot.copy(), np.zeros(6), np.zeros((1, 6)), one, one, rot.copy(), np.zeros(1), np.zeros((1, 4)),
                 np.zeros((1, 4)), np.ones((1, 4)), np.ones(1), np.zeros((1, 3)), p, True, 0.0, False)
    crash_flags(np.zeros(7), np.zeros(6), rot.copy(), one, one, one, np.zeros(1, dtype=np.bool_), 0.0,
                np.zeros(1, dtype=np.bool_))
    all_finite(np.zeros(1))
    all_finite(np.zeros((1, 2)))
    physics_substeps(0, 0, 0, 0, 0, rot.copy(), np.zeros(6), np.zeros((1, 6)), one, one, rot.copy(),
                     np.zeros(1), np.zeros((1, 4)), np.zeros((1, 4)), np.ones((1, 4)), np.ones(1), np.zeros((1, 3)), p,
                     True, 0.0, False)
    return time.perf_counter() - start
