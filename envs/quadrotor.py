"""MuJoCo quadrotor swarm: the N-drone scene, the rotor model and the low-level flight stack.

    swarm = QuadrotorSwarm(FlightConfig(n_drones=50))
    swarm.reset(positions)                          # (n, 3) m, hovering with rotors at hover thrust
    swarm.step_acceleration(acc_xy, z_ref)          # one control step: (n, 2) m/s² world, (n,) m
    p, v = swarm.positions(), swarm.velocities()    # (n, 3) copies

**Scene.** ``assets/scene.xml`` plus ``assets/quad/quad.xml`` attached N times with ``dm_control.mjcf``
(:func:`compose_mjcf`)
under the prefixes ``drone_0/`` ... (``drone_7/imu``, ``drone_7/root``); compiled once per
``(n_drones, physics_dt, integrator, floor_contact, sensors)`` and cached (:func:`build_model`), so a
reset restores state and never rebuilds. Drones collide with the floor only (never with each other).

**One control step** (``control_dt``, the swarm-law rate) is ``control_dt / physics_dt`` physics steps:

* control rate: altitude PD ``a_z = k_pz (z_ref - z) - k_dz v_z`` and the converter (``"geometric"`` or
  ``"paper"``, :mod:`herdsim.controllers.converter`) give ``R_d`` and the collective thrust T;
* physics rate, with R and Ω re-read each step: geometric attitude control + mixer
  (:class:`herdsim.controllers.attitude.AttitudeMixer`) -> rotor commands; first-order motor lag
  ``f += α (f_cmd - f)``, ``α = 1 - exp(-dt/τ)``; body wrench ``[Σf, Mx, My, Σ ±k_m f]`` rotated to the
  world frame and written to ``data.xfrc_applied`` in one assignment; optional linear drag ``-c v``.

``step_attitude`` and ``step_rotor_thrusts`` enter the same physics step lower down (RL action types).

**Timestep** (measured, ``tests/test_quadrotor.py::test_timestep``): physics_dt = 5 ms, Euler. Halving it
changes a 20 s aggressive open-loop manoeuvre (±4 m/s², ~110 m flown) by 0.11 m / 0.03 m/s; implicitfast
gives the same trajectory (no velocity-dependent MuJoCo forces); RK4 halves the error (0.11 m against
an RK4 1.25 ms reference, Euler 0.21 m) at ~4.7x the MuJoCo cost (raw mj_step 137 vs 29 µs, N = 50).
**Speed** (``herdsim perf flight``): the stack adds about one raw ``mj_step`` per physics step at N = 50
and less per drone at N = 1000; airborne swarms skip floor collision detection (``CONTACT_MARGIN``).

Version history: v1 — first release.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import importlib.metadata
import inspect
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from herdsim.assets import asset_path
from herdsim.controllers.attitude import AttitudeMixer, allocation_matrix, pd_gains
from herdsim.controllers.base import check_choice, check_range
from herdsim.controllers.converter import GRAVITY, euler_to_matrix, get_converter, quat_to_matrix
from herdsim.envs.io import write_text

log = logging.getLogger(__name__)

INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
"""MuJoCo integrators by ``FlightConfig.integrator`` name."""

DRONE_PREFIX = "drone_{}/"
"""Name prefix of drone k's elements in the composed scene."""

KEYFRAME_SPACING = 2.0
"""Grid spacing (m) of the drones in the composed scene's ``hover`` keyframe."""

CONTACT_MARGIN = 0.05
"""Floor contacts are computed only while some drone may reach the floor within two control steps (m).

Checked once per control step: a drone can touch the floor when its origin height, extrapolated two control
steps ahead at its current descent rate, is below the collision box's bounding radius plus this margin.
An airborne swarm then skips collision detection, which costs as much as the rest of mj_step at N = 50."""


@dataclass(frozen=True)
class FlightConfig:
    """Quadrotor physics and low-level flight control (SI units)."""

    n_drones: int = 50
    """Number of quadrotors."""
    physics_dt: float = 0.005
    """MuJoCo timestep (s); the attitude loop runs at this rate."""
    integrator: str = "euler"
    """MuJoCo integrator: 'euler' (semi-implicit), 'implicitfast' or 'rk4'."""
    control_dt: float = 0.02
    """Control step (s): swarm law, altitude hold and converter rate; an integer multiple of physics_dt."""
    motor_time_constant: float = 0.03
    """First-order rotor thrust lag τ (s); 0 means instantaneous rotors."""
    thrust_to_weight: float = 3.0
    """Total maximum rotor thrust over weight (each rotor: thrust_to_weight · m g / 4)."""
    drag_coefficient: float = 0.0
    """Linear translational drag c (N·s/m): force -c v on each drone."""
    floor_contact: bool = True
    """Collide drones with the floor (take-off and landing); False disables contacts (airborne-only runs)."""
    sensors: bool = False
    """Compute the imu gyro / accelerometer / framequat sensors each step (the flight stack never reads them)."""
    k_pz: float = 16.0
    """Altitude-hold proportional gain (1/s², per unit mass)."""
    k_dz: float = 5.6
    """Altitude-hold derivative gain (1/s, per unit mass)."""
    attitude_omega_n: float = 20.0
    """Roll/pitch natural frequency ω_n (rad/s): K_R = J ω_n², K_Ω = 2 ζ ω_n J."""
    yaw_omega_n: float = 8.0
    """Yaw natural frequency (rad/s)."""
    attitude_zeta: float = 0.9
    """Attitude damping ratio ζ (all axes)."""
    max_tilt: float = math.radians(30.0)
    """Largest tilt of the thrust axis from vertical that the converter commands (rad)."""
    converter: str = "geometric"
    """Acceleration -> attitude converter: 'geometric' (Lee/Mellinger) or 'paper' (§5.3 formula, ENU)."""

    def __post_init__(self) -> None:
        owner = type(self).__name__
        if not isinstance(self.n_drones, (int, np.integer)) or self.n_drones < 1:
            raise ValueError(f"{owner}.n_drones = {self.n_drones!r} is invalid: it must be an integer >= 1")
        check_range(owner, "physics_dt", self.physics_dt, 0.0, 0.05, low_open=True)
        check_choice(owner, "integrator", self.integrator, tuple(INTEGRATORS))
        check_range(owner, "control_dt", self.control_dt, self.physics_dt, 1.0)
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"{owner}.control_dt = {self.control_dt!r} is invalid: it must be an integer "
                             f"multiple of physics_dt = {self.physics_dt!r} (ratio {ratio:.6g})")
        check_range(owner, "motor_time_constant", self.motor_time_constant, 0.0, 1.0)
        check_range(owner, "thrust_to_weight", self.thrust_to_weight, 1.0, 20.0, low_open=True)
        check_range(owner, "drag_coefficient", self.drag_coefficient, 0.0)
        check_range(owner, "k_pz", self.k_pz, 0.0)
        check_range(owner, "k_dz", self.k_dz, 0.0)
        check_range(owner, "attitude_omega_n", self.attitude_omega_n, 0.0, low_open=True)
        check_range(owner, "yaw_omega_n", self.yaw_omega_n, 0.0, low_open=True)
        check_range(owner, "attitude_zeta", self.attitude_zeta, 0.0, low_open=True)
        check_range(owner, "max_tilt", self.max_tilt, 0.0, math.radians(80.0), low_open=True)
        check_choice(owner, "converter", self.converter, ("geometric", "paper"))

    @property
    def n_substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt / self.physics_dt)


# --- scene ---------------------------------------------------------------------------------------------
FRAME_JOINT = "root"
"""Name of each drone's free joint, carried by its attachment frame (MuJoCo name ``drone_<k>/root/``)."""


def compose_mjcf(n_drones: int) -> mjcf.RootElement:
    """``scene.xml`` with ``quad.xml`` attached ``n_drones`` times through ``dm_control.mjcf``.

    Each copy is renamed ``drone_<k>`` so every element is prefixed ``drone_<k>/`` (``drone_7/imu``). A
    free joint must sit on a top-level body, and an attachment frame is one, so the robot's own free joint
    moves to the frame: each drone is the frame body ``drone_<k>/`` (the joint ``drone_<k>/root/``) with the
    robot's body ``drone_<k>/quad`` welded inside. The robot's keyframe is replaced by one scene ``hover``
    keyframe (drones on a square grid ``KEYFRAME_SPACING`` apart at the robot keyframe's pose).
    """
    arena = mjcf.from_path(str(asset_path("scene.xml")))
    robot_hover = None
    for k in range(n_drones):
        drone = mjcf.from_path(str(asset_path("quad/quad.xml")))
        drone.model = f"drone_{k}"
        drone.find("joint", FRAME_JOINT).remove()
        drone.find("body", "quad").pos = None  # the frame's free joint carries the pose: frame = body origin
        hover = drone.find("key", "hover")
        robot_hover = np.asarray(hover.qpos, dtype=float) if robot_hover is None else robot_hover
        hover.remove()
        arena.attach(drone).add("freejoint", name=FRAME_JOINT)
    side = math.ceil(math.sqrt(n_drones))
    k = np.arange(n_drones)
    qpos = np.tile(robot_hover, (n_drones, 1))
    qpos[:, 0] = (k % side - (side - 1) / 2) * KEYFRAME_SPACING
    qpos[:, 1] = (k // side - (side - 1) / 2) * KEYFRAME_SPACING
    arena.keyframe.add("key", name="hover", qpos=qpos.ravel())
    return arena


def cache_dir() -> Path:
    """Where composed scenes are kept between runs: ``$HERDSIM_CACHE`` or ``~/.cache/herdsim``."""
    return Path(os.environ.get("HERDSIM_CACHE", Path.home() / ".cache" / "herdsim"))


def composed_xml(n_drones: int) -> str:
    """MJCF text of the N-drone scene, composed once (``dm_control.mjcf`` costs ~20 ms per drone) and then
    read back from :func:`cache_dir`, keyed by the asset files, the composing code and dm_control's version."""
    digest = hashlib.sha256()
    for name in ("scene.xml", "quad/quad.xml"):
        digest.update(asset_path(name).read_bytes())
    digest.update(inspect.getsource(compose_mjcf).encode())
    digest.update(f"{n_drones}|{importlib.metadata.version('dm-control')}".encode())
    path = cache_dir() / f"scene_{n_drones}_{digest.hexdigest()[:16]}.xml"
    if path.exists():
        return path.read_text()
    xml = compose_mjcf(n_drones).to_xml_string()
    try:
        write_text(path, xml)
    except OSError as err:  # an unwritable cache only costs the composition next time
        log.warning("could not cache the composed scene at %s: %s", path, err)
    return xml


@functools.lru_cache(maxsize=8)
def _compiled(n_drones: int) -> mujoco.MjModel:
    """The composed N-drone model with the asset files' own options (compiled once per process)."""
    return mujoco.MjModel.from_xml_string(composed_xml(n_drones))


@functools.lru_cache(maxsize=16)
def _configured(n_drones: int, physics_dt: float, integrator: str, floor_contact: bool,
                sensors: bool) -> mujoco.MjModel:
    model = _compiled(n_drones).__copy__()
    model.opt.timestep = physics_dt
    model.opt.integrator = INTEGRATORS[integrator]
    if not floor_contact:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    if not sensors:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
    return model


def build_model(n_drones: int, config: FlightConfig | None = None) -> mujoco.MjModel:
    """The compiled N-drone scene with ``config``'s timestep, integrator and contact/sensor flags.

    Cached per ``(n_drones, physics_dt, integrator, floor_contact, sensors)``: treat the returned model as
    read-only; each :class:`QuadrotorSwarm` works on its own copy (so moving its cameras is safe).
    """
    c = config or FlightConfig(n_drones=n_drones)
    return _configured(n_drones, c.physics_dt, c.integrator, c.floor_contact, c.sensors)


def _contiguous(addresses: np.ndarray, stride: int, what: str) -> int:
    """First address of ``addresses`` after checking they are ``stride`` apart (so views can be used)."""
    if not np.array_equal(addresses, addresses[0] + stride * np.arange(len(addresses))):
        raise RuntimeError(f"drone {what} are not contiguous in the composed model: {addresses[:4]}...")
    return int(addresses[0])


# --- swarm ---------------------------------------------------------------------------------------------
class QuadrotorSwarm:
    """N quadrotors in one MuJoCo world, driven through the batched flight stack.

    **Actions** (each call runs one control step of ``n_substeps`` physics steps):
    ``step_acceleration(acc_xy (n, 2) m/s², z_ref (n,) m, yaw_ref)``,
    ``step_attitude(attitude (n, 4) quaternion w-x-y-z or (n, 3) roll-pitch-yaw rad, thrust (n,) N)``,
    ``step_rotor_thrusts(thrust (n, 4) N)``.

    **State** (copies, world ENU unless said): ``positions()`` (n, 3) m (body origin), ``velocities()``
    (n, 3) m/s, ``quaternions()`` (n, 4), ``rotation_matrices()`` (n, 3, 3) body-to-world,
    ``angular_velocities()`` (n, 3) rad/s body frame, ``rotor_thrusts()`` (n, 4) N, ``time`` s.

    **Vehicle** (from the compiled model): ``mass`` kg, ``inertia`` (3, 3) kg m² about the COM (body
    frame), ``rotor_xy`` (4, 2) m from the COM, ``max_rotor_thrust`` and ``hover_rotor_thrust`` N,
    ``rest_height`` m (body-origin height of a drone standing on the floor).

    Args:
        config: flight configuration (``n_drones`` sets the swarm size).
    """

    def __init__(self, config: FlightConfig | None = None) -> None:
        self.config = c = config or FlightConfig()
        self.n = n = c.n_drones
        self.model = m = copy.copy(build_model(n, c))
        self.data = d = mujoco.MjData(m)
        self.control_dt = c.control_dt
        self.physics_dt = c.physics_dt
        self.n_substeps = c.n_substeps

        def ids(kind: mujoco.mjtObj, name: str) -> np.ndarray:
            return np.array([mujoco.mj_name2id(m, kind, DRONE_PREFIX.format(k) + name) for k in range(n)])

        bodies = ids(mujoco.mjtObj.mjOBJ_BODY, "quad")  # the robot body inside each attachment frame
        joints = ids(mujoco.mjtObj.mjOBJ_JOINT, FRAME_JOINT + "/")
        b0 = _contiguous(bodies, 2, "bodies")  # frame body, robot body, frame body, ...
        q0 = _contiguous(m.jnt_qposadr[joints], 7, "qpos addresses")
        v0 = _contiguous(m.jnt_dofadr[joints], 6, "dof addresses")
        self.body_ids = bodies

        # Vehicle data, read once from drone 0 (all drones are copies of one robot file).
        self.mass = float(m.body_mass[b0])
        principal = quat_to_matrix(m.body_iquat[b0])
        self.inertia = principal @ np.diag(m.body_inertia[b0]) @ principal.T
        com = m.body_ipos[b0]
        rotor_sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"drone_0/rotor{i}") for i in range(4)]
        self.rotor_xy = m.site_pos[rotor_sites, :2] - com[:2]
        yaw_sign = m.numeric("drone_0/rotor_yaw_sign").data.copy()
        self.yaw_torque_constant = float(m.numeric("drone_0/yaw_torque_constant").data[0])
        self.hover_rotor_thrust = self.mass * GRAVITY / 4.0
        self.max_rotor_thrust = c.thrust_to_weight * self.hover_rotor_thrust
        collision = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "drone_0/collision")
        self.rest_height = float(m.geom_size[collision, 2] - m.geom_pos[collision, 2])
        self._contact_height = float(m.geom_rbound[collision] + np.linalg.norm(m.geom_pos[collision])
                                     + CONTACT_MARGIN)

        self.allocation = allocation_matrix(self.rotor_xy, yaw_sign, self.yaw_torque_constant)
        k_r, k_omega = pd_gains(np.diag(self.inertia), [c.attitude_omega_n, c.attitude_omega_n, c.yaw_omega_n],
                                c.attitude_zeta)
        self.attitude_gains = (k_r, k_omega)
        self._mixer = AttitudeMixer(n, self.inertia, k_r, k_omega, self.allocation, self.max_rotor_thrust)
        self._convert = get_converter(c.converter)
        self._alpha = 1.0 - math.exp(-c.physics_dt / c.motor_time_constant) if c.motor_time_constant > 0 else 1.0
        body_wrench = np.zeros((4, 3, 2))  # rotor thrusts -> body [force | moment] columns
        body_wrench[:, 2, 0] = 1.0
        body_wrench[:, :, 1] = self.allocation[1:].T
        self._body_wrench_map = body_wrench.reshape(4, 6)
        self._contact_bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)

        # Views into MjData (fixed buffers, never reallocated) and preallocated work arrays.
        self._qpos = d.qpos[q0:q0 + 7 * n].reshape(n, 7)
        self._qvel = d.qvel[v0:v0 + 6 * n].reshape(n, 6)
        self._xmat = d.xmat[b0:b0 + 2 * n:2].reshape(n, 3, 3)
        self._omega = self._qvel[:, 3:]
        self._xfrc = d.xfrc_applied[b0:b0 + 2 * n:2].reshape(n, 2, 3)
        self._xfrc_columns = self._xfrc.transpose(0, 2, 1)  # (n, 3, 2): world [force | torque] columns
        self._rot_d_t = np.zeros((n, 3, 3))
        self._thrust_des = np.zeros(n)
        self._command = np.zeros((n, 4))
        self._thrust = np.zeros((n, 4))
        self._work = np.zeros((n, 4))
        self._wrench = np.zeros((n, 3, 2))
        self._wrench_flat = self._wrench.reshape(n, 6)
        self._drag = np.zeros((n, 3))
        # Euler/implicitfast: mj_step2 then mj_step1, so xmat always matches qpos between steps; RK4 cannot
        # be split, so it steps whole and refreshes the kinematics after.
        self._integrate = ((mujoco.mj_step, mujoco.mj_kinematics) if c.integrator == "rk4"
                           else (mujoco.mj_step2, mujoco.mj_step1))
        self._contacts_on = True
        self.reset(m.key("hover").qpos.reshape(n, 7)[:, :3])

    # --- state -----------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.data.time)

    def positions(self) -> np.ndarray:
        """``(n, 3)`` body-origin positions (m, world)."""
        return self._qpos[:, :3].copy()

    def velocities(self) -> np.ndarray:
        """``(n, 3)`` linear velocities (m/s, world)."""
        return self._qvel[:, :3].copy()

    def quaternions(self) -> np.ndarray:
        """``(n, 4)`` body orientations, quaternions w-x-y-z."""
        return self._qpos[:, 3:].copy()

    def rotation_matrices(self) -> np.ndarray:
        """``(n, 3, 3)`` body-to-world rotations (column 2 is the thrust axis)."""
        return self._xmat.copy()

    def angular_velocities(self) -> np.ndarray:
        """``(n, 3)`` angular velocities (rad/s, body frame)."""
        return self._omega.copy()

    def rotor_thrusts(self) -> np.ndarray:
        """``(n, 4)`` current (lagged) rotor thrusts (N)."""
        return self._thrust.copy()

    def reset(self, positions: np.ndarray, yaw: np.ndarray | float = 0.0, airborne: bool = True) -> None:
        """Restore the swarm to rest at ``positions`` (state reset; the model is never rebuilt).

        Args:
            positions: ``(n, 3)`` body-origin positions (m). On the ground (``airborne=False``) heights
                below ``rest_height`` are raised to it.
            yaw: ``(n,)`` or scalar heading (rad).
            airborne: rotors at hover thrust and the attitude target level (hovering), else rotors stopped.
        """
        p = np.array(positions, dtype=float)
        if p.shape != (self.n, 3):
            raise ValueError(f"positions must be ({self.n}, 3), got {p.shape}")
        yaw = np.broadcast_to(np.asarray(yaw, dtype=float), (self.n,))
        mujoco.mj_resetData(self.model, self.data)
        if not airborne:
            p[:, 2] = np.maximum(p[:, 2], self.rest_height)
        self._qpos[:, :3] = p
        self._qpos[:, 3:] = np.column_stack([np.cos(yaw / 2), np.zeros((self.n, 2)), np.sin(yaw / 2)])
        rot = euler_to_matrix(0.0, 0.0, yaw)
        self._rot_d_t[:] = rot.transpose(0, 2, 1)
        self._thrust_des[:] = self.mass * GRAVITY
        self._thrust[:] = self.hover_rotor_thrust if airborne else 0.0
        self._command[:] = self._thrust
        self._contacts_on = not self.model.opt.disableflags & self._contact_bit
        self._update_contacts()
        mujoco.mj_step1(self.model, self.data)

    # --- actions ---------------------------------------------------------------------------------------
    def step_acceleration(self, acc_xy: np.ndarray, z_ref: np.ndarray | float,
                          yaw_ref: np.ndarray | float = 0.0) -> None:
        """One control step tracking horizontal accelerations at a reference altitude.

        Args:
            acc_xy: ``(n, 2)`` desired horizontal accelerations (m/s², world).
            z_ref: ``(n,)`` or scalar altitude reference (m); altitude hold gives ``a_z``.
            yaw_ref: ``(n,)`` or scalar heading (rad).
        """
        c = self.config
        acc = np.empty((self.n, 3))
        acc[:, :2] = acc_xy
        acc[:, 2] = c.k_pz * (z_ref - self._qpos[:, 2]) - c.k_dz * self._qvel[:, 2]
        rot_d, thrust = self._convert(acc, yaw_ref, self.mass, GRAVITY, c.max_tilt)
        self._run_attitude(rot_d, thrust)

    def step_attitude(self, attitude: np.ndarray, thrust: np.ndarray) -> None:
        """One control step tracking attitudes with a collective thrust.

        Args:
            attitude: ``(n, 4)`` quaternions w-x-y-z, or ``(n, 3)`` roll, pitch, yaw (rad, Z-Y-X order).
            thrust: ``(n,)`` collective thrust (N), applied along the current thrust axis.
        """
        att = np.asarray(attitude, dtype=float)
        if att.shape == (self.n, 4):
            rot_d = quat_to_matrix(att)
        elif att.shape == (self.n, 3):
            rot_d = euler_to_matrix(att[:, 0], att[:, 1], att[:, 2])
        else:
            raise ValueError(f"attitude must be ({self.n}, 4) quaternions or ({self.n}, 3) roll-pitch-yaw, "
                             f"got {att.shape}")
        self._run_attitude(rot_d, thrust)

    def step_rotor_thrusts(self, thrust: np.ndarray) -> None:
        """One control step with rotor thrust commands ``(n, 4)`` (N, clipped to ``[0, max_rotor_thrust]``)."""
        np.clip(thrust, 0.0, self.max_rotor_thrust, out=self._command)
        self._physics_steps(attitude=False)

    # --- the physics step (shared by all action types) -------------------------------------------------
    def _run_attitude(self, rot_d: np.ndarray, thrust: np.ndarray | float) -> None:
        """Hold the attitude target ``R_d`` ``(n, 3, 3)`` and thrust ``(n,)`` N for one control step."""
        self._rot_d_t[:] = rot_d.transpose(0, 2, 1)
        self._thrust_des[:] = thrust
        self._physics_steps(attitude=True)

    def _update_contacts(self) -> None:
        """Enable floor contacts only while a drone may reach the floor (see ``CONTACT_MARGIN``).

        Lowest height two control steps ahead, bounded below by the lowest drone at the fastest descent.
        """
        if not self.config.floor_contact:
            return
        ahead = self._qpos[:, 2].min() + min(self._qvel[:, 2].min(), 0.0) * (2.0 * self.control_dt)
        near = bool(ahead < self._contact_height)
        if near != self._contacts_on:
            flags = self.model.opt.disableflags
            self.model.opt.disableflags = flags & ~self._contact_bit if near else flags | self._contact_bit
            self._contacts_on = near

    def _physics_steps(self, attitude: bool) -> None:
        """``n_substeps`` physics steps: [attitude control + mixer ->] motor lag -> world wrench -> integrate.

        The attitude loop re-reads R (``xmat``, refreshed after every integration) and Ω each step.
        """
        self._update_contacts()
        m, d = self.model, self.data
        integrate, refresh = self._integrate
        mixer, rot_d_t, rot, omega, thrust_des = self._mixer, self._rot_d_t, self._xmat, self._omega, self._thrust_des
        command, thrust, work, alpha = self._command, self._thrust, self._work, self._alpha
        body_map, wrench, wrench_flat, xfrc_columns = (self._body_wrench_map, self._wrench, self._wrench_flat,
                                                       self._xfrc_columns)
        drag = self.config.drag_coefficient
        for _ in range(self.n_substeps):
            if attitude:
                mixer(rot_d_t, rot, omega, thrust_des, out=command)
            np.subtract(command, thrust, out=work)
            work *= alpha
            thrust += work
            np.matmul(thrust, body_map, out=wrench_flat)
            np.matmul(rot, wrench, out=xfrc_columns)
            if drag > 0.0:
                np.multiply(self._qvel[:, :3], -drag, out=self._drag)
                self._xfrc[:, 0] += self._drag
            integrate(m, d)
            refresh(m, d)
