"""MuJoCo quadrotor swarm: scene composition, contacts, flight-stack responses, reset and caching."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from herdsim.assets import asset_path
from herdsim.envs.physics import quadrotor
from herdsim.envs.physics.quadrotor import FlightConfig, QuadrotorSwarm, build_model, compose_mjcf

NAMED = {  # object type -> count attribute, for every element a scene can hold here
    mujoco.mjtObj.mjOBJ_BODY: "nbody", mujoco.mjtObj.mjOBJ_JOINT: "njnt", mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
    mujoco.mjtObj.mjOBJ_SITE: "nsite", mujoco.mjtObj.mjOBJ_CAMERA: "ncam", mujoco.mjtObj.mjOBJ_LIGHT: "nlight",
    mujoco.mjtObj.mjOBJ_MATERIAL: "nmat", mujoco.mjtObj.mjOBJ_TEXTURE: "ntex",
    mujoco.mjtObj.mjOBJ_SENSOR: "nsensor", mujoco.mjtObj.mjOBJ_NUMERIC: "nnumeric", mujoco.mjtObj.mjOBJ_KEY: "nkey",
}


def names(model: mujoco.MjModel, kind: mujoco.mjtObj) -> list[str]:
    return [mujoco.mj_id2name(model, kind, i) for i in range(getattr(model, NAMED[kind]))]


def steps(swarm: QuadrotorSwarm, seconds: float) -> int:
    return round(seconds / swarm.control_dt)


@pytest.mark.parametrize("path", ["quad/quad.xml", "scene.xml"])
def test_asset_files_have_named_elements(path):
    model = mujoco.MjModel.from_xml_path(str(asset_path(path)))
    for kind in NAMED:
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # the world body is unnamed by design
        assert all(names(model, kind)[start:]), f"unnamed {kind.name} in {path}"


def test_missing_asset_error_says_how_to_fix():
    with pytest.raises(FileNotFoundError, match="reinstall herdsim"):
        asset_path("quad/nope.xml")


def test_composed_scene_names_and_counts():
    n = 5
    model = build_model(n)
    for kind in NAMED:
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0
        assert all(names(model, kind)[start:]), f"unnamed {kind.name} in the composed scene"
    for kind, per_drone in ((mujoco.mjtObj.mjOBJ_BODY, 1), (mujoco.mjtObj.mjOBJ_JOINT, 1),
                            (mujoco.mjtObj.mjOBJ_SITE, 5), (mujoco.mjtObj.mjOBJ_SENSOR, 3)):
        found = [x for x in names(model, kind) if x and x.startswith("drone_")]
        assert len(found) == n * per_drone
        assert {x.split("/")[0] for x in found} == {f"drone_{k}" for k in range(n)}
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "drone_4/imu") >= 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "drone_4/root/") >= 0  # on the attachment frame
    assert model.ncam >= 2 and {"top", "chase"} <= set(names(model, mujoco.mjtObj.mjOBJ_CAMERA))
    assert model.nu == 0  # no actuators: thrust goes through xfrc_applied
    colliding = (model.geom_contype | model.geom_conaffinity) > 0
    drone_bodies = model.geom_bodyid[colliding & (model.geom_bodyid > 0)]
    robot_bodies = [model.body(f"drone_{k}/").id for k in range(n)]
    np.testing.assert_array_equal(np.bincount(drone_bodies, minlength=model.nbody)[robot_bodies], 1)
    assert np.bincount(drone_bodies, minlength=model.nbody).sum() == n  # one collision geom per drone
    assert model.key("hover").qpos.shape == (7 * n,)


def test_dm_control_composition_copies_the_robot_file_per_drone():
    """Each attachment is the robot file under its prefix: same bodies' physics, one free joint each."""
    n = 3
    robot = mujoco.MjModel.from_xml_path(str(asset_path("quad/quad.xml")))
    scene = mujoco.MjModel.from_xml_string(compose_mjcf(n).to_xml_string())
    quad = robot.body("quad").id
    assert scene.nbody == 1 + n  # the robot body is fused into its attachment frame
    for k in range(n):
        body = scene.body(f"drone_{k}/").id
        for field in ("body_mass", "body_inertia", "body_iquat"):
            np.testing.assert_allclose(getattr(scene, field)[body], getattr(robot, field)[quad], err_msg=field)
        assert scene.body_parentid[body] == 0
        assert scene.jnt_type[scene.body_jntadr[body]] == mujoco.mjtJoint.mjJNT_FREE
        for kind in (mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_SENSOR):
            mine = [x.removeprefix(f"drone_{k}/") for x in names(scene, kind) if x.startswith(f"drone_{k}/")]
            assert mine == names(robot, kind)
    hover = scene.key("hover").qpos.reshape(n, 7)
    np.testing.assert_array_equal(hover[:, 2:], np.tile(robot.key("hover").qpos[2:], (n, 1)))


def test_composed_scene_is_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("HERDSIM_CACHE", str(tmp_path))
    first = quadrotor.composed_xml(2)
    cached = list(tmp_path.glob("scene_2_*.xml"))
    assert len(cached) == 1 and cached[0].read_text() == first
    assert quadrotor.composed_xml(2) == first


def test_vehicle_data():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=1))
    assert swarm.mass == pytest.approx(1.325)
    np.testing.assert_allclose(np.diag(swarm.inertia), [0.011307, 0.012245, 0.022387], rtol=1e-3)
    np.testing.assert_allclose(np.abs(swarm.rotor_xy), 0.13)
    assert swarm.max_rotor_thrust * 4 / (swarm.mass * 9.81) == pytest.approx(3.0)
    assert np.linalg.matrix_rank(swarm.allocation) == 4


def test_no_drone_drone_contacts_but_floor_holds():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=2))
    m, d = swarm.model, swarm.data
    swarm.reset(np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.02]]))  # overlapping boxes in the air
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)  # force collision detection on
    for _ in range(50):
        mujoco.mj_step(m, d)
        assert d.ncon == 0
    swarm.reset(np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]), airborne=False)  # on the ground, rotors off
    for _ in range(steps(swarm, 1.0)):
        swarm.step_rotor_thrusts(np.zeros((2, 4)))
    np.testing.assert_allclose(swarm.positions()[:, 2], swarm.rest_height, atol=0.01)
    assert d.ncon > 0 and set(d.contact.geom[: d.ncon].ravel()) >= {m.geom("floor").id}


def test_airborne_swarm_skips_collision_detection():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=3))
    swarm.step_acceleration(np.zeros((3, 2)), 1.0)
    assert swarm.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    off = QuadrotorSwarm(FlightConfig(n_drones=3, floor_contact=False))
    off.reset(np.zeros((3, 3)), airborne=False)
    off.step_rotor_thrusts(np.zeros((3, 4)))
    assert off.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT and off.data.ncon == 0


def test_hover_keyframe_holds_altitude():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=4))
    start = swarm.model.key("hover").qpos.reshape(4, 7)[:, :3]
    swarm.reset(start)
    worst = 0.0
    for _ in range(steps(swarm, 2.0)):
        swarm.step_acceleration(np.zeros((4, 2)), start[:, 2])
        worst = max(worst, np.abs(swarm.positions() - start).max())
    assert worst < 0.01
    np.testing.assert_allclose(swarm.rotor_thrusts(), swarm.hover_rotor_thrust, rtol=1e-6)


def test_altitude_step_overshoot_and_settling():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=1))
    swarm.reset(np.array([[0.0, 0.0, 1.0]]))
    z = []
    for _ in range(steps(swarm, 4.0)):
        swarm.step_acceleration(np.zeros((1, 2)), 2.0)
        z.append(swarm.positions()[0, 2])
    z = np.array(z)
    assert z.max() - 2.0 <= 0.2 * 1.0  # overshoot ≤ 20 % of the 1 m step (measured 4.6 %)
    assert abs(z[-1] - 2.0) < 0.005
    assert np.argmax(z > 1.9) * swarm.control_dt < 1.0  # 90 % reached within 1 s


def test_horizontal_acceleration_integrates_to_velocity():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=2))
    swarm.reset(np.array([[0.0, 0.0, 2.0], [0.0, 3.0, 2.0]]))
    command = np.array([[1.0, 0.0], [0.0, -1.0]])
    for _ in range(steps(swarm, 1.0)):
        swarm.step_acceleration(command, 2.0)
    np.testing.assert_allclose(swarm.velocities()[:, :2], command, atol=0.1)  # 1 m/s after 1 s (±10 %)
    for _ in range(steps(swarm, 1.0)):
        swarm.step_acceleration(np.zeros((2, 2)), 2.0)
    np.testing.assert_allclose(swarm.velocities()[:, :2], command, atol=0.01)  # all of it once settled
    np.testing.assert_allclose(swarm.positions()[:, 2], 2.0, atol=0.01)


def test_attitude_and_rotor_thrust_entry_points():
    swarm = QuadrotorSwarm(FlightConfig(n_drones=2))
    start = swarm.positions()
    hover = swarm.mass * 9.81
    pitch = math.radians(10)
    for _ in range(steps(swarm, 1.0)):
        swarm.step_attitude(np.array([[0.0, pitch, 0.0], [0.0, 0.0, 0.0]]), np.full(2, hover / math.cos(pitch)))
    roll_pitch = np.degrees(np.arcsin(swarm.rotation_matrices()[:, 0, 2]))
    np.testing.assert_allclose(roll_pitch, [10.0, 0.0], atol=0.05)
    assert swarm.velocities()[0, 0] > 1.0 and abs(swarm.velocities()[1, 0]) < 1e-9
    quat = swarm.quaternions()
    swarm.step_attitude(quat, np.full(2, hover))  # quaternion form accepted
    swarm.reset(start)
    for _ in range(steps(swarm, 1.0)):
        swarm.step_rotor_thrusts(np.full((2, 4), swarm.hover_rotor_thrust))
    np.testing.assert_allclose(swarm.positions(), start, atol=1e-9)


def test_motor_lag_is_first_order():
    cfg = FlightConfig(n_drones=1, motor_time_constant=0.05)
    swarm = QuadrotorSwarm(cfg)
    swarm.reset(np.array([[0.0, 0.0, 5.0]]), airborne=False)
    swarm.step_rotor_thrusts(np.full((1, 4), 4.0))
    expected = 4.0 * (1.0 - math.exp(-cfg.control_dt / cfg.motor_time_constant))
    np.testing.assert_allclose(swarm.rotor_thrusts(), expected, rtol=1e-12)


def test_reset_restores_state_exactly():
    def fly(swarm):
        rng = np.random.default_rng(7)
        swarm.reset(np.array([[0.0, 0.0, 2.0], [4.0, 0.0, 2.5], [0.0, 4.0, 1.5]]), yaw=[0.0, 0.5, -1.0])
        out = []
        for _ in range(steps(swarm, 1.0)):
            swarm.step_acceleration(rng.normal(0.0, 3.0, (3, 2)), 2.0, yaw_ref=0.3)
            out.append(np.concatenate([swarm.positions().ravel(), swarm.quaternions().ravel(),
                                       swarm.rotor_thrusts().ravel()]))
        return np.array(out)

    cfg = FlightConfig(n_drones=3)
    swarm = QuadrotorSwarm(cfg)
    first = fly(swarm)
    np.testing.assert_array_equal(fly(swarm), first)  # after reset, bit for bit
    np.testing.assert_array_equal(fly(QuadrotorSwarm(cfg)), first)  # as after a fresh build


def test_model_is_compiled_once():
    cfg = FlightConfig(n_drones=6)
    compiled, configured = quadrotor._compiled.cache_info(), quadrotor._configured.cache_info()
    a, b = QuadrotorSwarm(cfg), QuadrotorSwarm(cfg)
    assert quadrotor._compiled.cache_info().misses - compiled.misses <= 1  # composed and compiled once
    assert quadrotor._configured.cache_info().hits - configured.hits >= 1  # the second swarm hit the cache
    QuadrotorSwarm(FlightConfig(n_drones=6, k_pz=4.0, k_dz=3.0))  # gains are not part of the model
    assert quadrotor._configured.cache_info().hits - configured.hits >= 2
    assert build_model(6, cfg) is build_model(6, cfg)
    assert a.model is not b.model  # each swarm owns a copy (contact flags, camera poses)


def test_config_validation():
    with pytest.raises(ValueError, match=r"control_dt.*integer multiple"):
        FlightConfig(physics_dt=0.003, control_dt=0.02)
    with pytest.raises(ValueError, match="integrator"):
        FlightConfig(integrator="verlet")
    with pytest.raises(ValueError, match="converter"):
        FlightConfig(converter="nope")
    assert FlightConfig(physics_dt=0.0025, control_dt=0.02).n_substeps == 8


def test_paper_converter_flies_like_geometric():
    runs = []
    for converter in ("geometric", "paper"):
        swarm = QuadrotorSwarm(FlightConfig(n_drones=1, converter=converter))
        swarm.reset(np.array([[0.0, 0.0, 2.0]]))
        for _ in range(steps(swarm, 2.0)):
            swarm.step_acceleration(np.array([[1.5, -1.0]]), 2.0)
        runs.append(swarm.positions())
    np.testing.assert_allclose(runs[0], runs[1], atol=0.01)


def manoeuvre(physics_dt: float, seconds: float = 20.0) -> np.ndarray:
    """Open-loop aggressive flight of 3 drones: ±4 m/s² sinusoids (tilts to 22°) and ±1 m altitude steps."""
    cfg = FlightConfig(n_drones=3, physics_dt=physics_dt)
    swarm = QuadrotorSwarm(cfg)
    swarm.reset(np.array([[0.0, 0.0, 3.0], [5.0, 0.0, 3.0], [0.0, 5.0, 3.0]]))
    gain = np.array([[1.0], [0.5], [-1.0]])
    out = []
    for i in range(round(seconds / cfg.control_dt)):
        t = i * cfg.control_dt
        swarm.step_acceleration(gain * [4.0 * math.sin(1.5 * t), 4.0 * math.cos(1.1 * t)],
                                3.0 + math.copysign(1.0, math.sin(0.4 * t)))
        out.append(np.concatenate([swarm.positions(), swarm.velocities()], axis=1))
    return np.array(out)


def test_timestep():
    """Halving physics_dt (5 -> 2.5 ms) changes a 20 s aggressive open-loop manoeuvre by < 0.25 m.

    Measured: 0.12 m max position difference over ~110 m flown (errors integrate twice: open loop in x, y),
    velocity difference 0.03 m/s. Against an RK4 1.25 ms reference, Euler 5 ms is off by 0.21 m, 2.5 ms by
    0.09 m (first order: the attitude loop itself runs at the physics rate); implicitfast equals Euler here.
    """
    coarse, fine = manoeuvre(0.005), manoeuvre(0.0025)
    assert np.abs(coarse[..., :3] - fine[..., :3]).max() < 0.25
    assert np.abs(coarse[..., 3:] - fine[..., 3:]).max() < 0.05
    assert np.ptp(fine[:, :, 0]) > 50.0  # it did fly far


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_physics_substeps_call_mujoco_as_the_python_bindings_do(integrator):
    """The compiled control step calls MuJoCo's C functions through ctypes (``mujoco_c_functions``): the same
    flight as the flight kernel plus the bindings' own ``mj_step2``/``mj_step1`` (RK4: ``mj_step``,
    ``mj_kinematics``) stepped from Python, bit for bit, over a manoeuvre that tilts the drones."""
    from herdsim.controllers import flight_kernels as fk

    swarm = QuadrotorSwarm(FlightConfig(n_drones=4, integrator=integrator))
    model, data = swarm.model, mujoco.MjData(swarm.model)
    mujoco.mj_copyData(data, model, swarm.data)
    integrate, refresh = ((mujoco.mj_step, mujoco.mj_kinematics) if integrator == "rk4"
                          else (mujoco.mj_step2, mujoco.mj_step1))
    thrust, command = swarm._thrust.copy(), swarm._command.copy()
    acc = np.array([[3.0, -1.0], [-2.0, 2.5], [0.0, 4.0], [1.0, 1.0]])
    z_ref = swarm.positions()[:, 2] + 1.0
    for _ in range(25):
        swarm.step_acceleration(acc, z_ref)
        rot_d_t, thrust_des = np.empty((4, 9)), np.empty(4)  # the same control-rate kernel on the copy
        fk.altitude_hold_convert(data.qpos, data.qvel, swarm._qpos_index, swarm._dof_index, acc, z_ref, np.zeros(4),
                                 swarm._nominal_mass, *swarm._gains[:2], quadrotor.GRAVITY, swarm._tan_tilt,
                                 swarm._mode, rot_d_t, thrust_des)
        for _ in range(swarm.n_substeps):
            fk.physics_step(data.xmat, data.qvel, data.xfrc_applied, swarm._body_index, swarm._dof_index, rot_d_t,
                            thrust_des, command, thrust, swarm._rotor_gain, swarm._alpha, swarm._no_external,
                            swarm._params, True, swarm._gains[2], False)
            integrate(model, data)
            refresh(model, data)
    np.testing.assert_array_equal(swarm.data.qpos, data.qpos)
    np.testing.assert_array_equal(swarm.data.qvel, data.qvel)
    assert np.abs(swarm.velocities()[:, :2]).max() > 1.0  # it did fly (not a hover that hides an error)


def test_swarm_pickles_and_flies_on_as_the_original():
    """Vector envs send swarms to worker processes: a pickled swarm (its MjData views and MuJoCo C functions
    bound again on unpickling) flies on bit for bit as the original."""
    import pickle

    swarm = QuadrotorSwarm(FlightConfig(n_drones=3))
    acc, z_ref = np.array([[1.0, 0.0], [0.0, -2.0], [0.5, 0.5]]), swarm.positions()[:, 2] + 0.5
    swarm.step_acceleration(acc, z_ref)
    twin = pickle.loads(pickle.dumps(swarm))
    for s in (swarm, twin):
        for _ in range(10):
            s.step_acceleration(acc, z_ref)
    np.testing.assert_array_equal(twin.data.qpos, swarm.data.qpos)
    assert np.abs(swarm.velocities()[:, :2]).max() > 0.1
