"""The compiled flight kernels equal the numpy flight stack they replaced (tests/oracles/flight_numpy.py).

Random states (hypothesis draws the size, the seed and the options; numpy draws the arrays): random
rotations and rates, saturating and zero thrusts, cut motors, per-drone thrust gains and motor lags, drag,
external forces, drones scattered over a larger MuJoCo state (index arrays). Every kernel matches its
oracle to 1e-10 and is permutation-equivariant over drones.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import flight_numpy as oracle

from herdsim.controllers import attitude, converter
from herdsim.controllers import flight_kernels as fk
from herdsim.controllers.attitude import allocation_matrix, pd_gains
from herdsim.controllers.converter import GRAVITY, quat_to_matrix
from herdsim.envs.physics.quadrotor import FlightConfig, QuadrotorSwarm, motor_alpha

TOL = 1e-10
SIZES = st.sampled_from([1, 2, 1000])
SEEDS = st.integers(0, 2**32 - 1)
MASS = 1.325
INERTIA = np.array([[0.0113, 0.0, 0.0007], [0.0, 0.0122, 0.0], [0.0007, 0.0, 0.0224]])
ALLOCATION = allocation_matrix(np.array([[0.13, -0.13], [0.13, 0.13], [-0.13, 0.13], [-0.13, -0.13]]),
                               np.array([-1.0, 1.0, -1.0, 1.0]), 0.0201)
F_MAX = 3.0 * MASS * GRAVITY / 4.0
K_R, K_OMEGA = pd_gains(np.diag(INERTIA), [20.0, 20.0, 8.0], 0.9)
PARAMS = fk.pack_params(INERTIA, K_R, K_OMEGA, ALLOCATION, F_MAX)


def rotations(rng: np.random.Generator, n: int, spread: float = 1.0) -> np.ndarray:
    """``(n, 3, 3)`` random rotations: near identity for small ``spread``, uniform for 1."""
    q = rng.normal(size=(n, 4))
    q[:, 0] += (1.0 - spread) * 10.0 * np.abs(q[:, 0]).max(initial=1.0)
    return quat_to_matrix(q)


def accelerations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Mixed scales: gentle, aggressive, free fall and beyond, exactly zero, purely vertical."""
    acc = rng.normal(0.0, 1.0, (n, 3)) * rng.choice([0.1, 3.0, 30.0, 1e4], (n, 1))
    acc[rng.random(n) < 0.1] = 0.0
    acc[rng.random(n) < 0.1, :2] = 0.0
    acc[rng.random(n) < 0.05, 2] = -GRAVITY
    return acc


def flight_state(rng: np.random.Generator, n: int) -> dict:
    """A random flight-stack state for ``n`` drones, scattered over larger MuJoCo-like arrays."""
    nbody = n + 3
    body_ids = rng.permutation(np.arange(1, nbody))[:n].astype(np.int64)
    dof_adr = 6 * rng.permutation(n + 2)[:n].astype(np.int64)
    rot = rotations(rng, n, spread=rng.choice([0.05, 1.0]))
    xmat = rng.normal(size=(nbody, 9))
    xmat[body_ids] = rot.reshape(n, 9)
    qvel = rng.normal(0.0, 2.0, 6 * (n + 2))
    qvel[rng.random(len(qvel)) < 0.05] *= 30.0  # fast spins: saturating moments
    rot_d = rotations(rng, n, spread=rng.choice([0.05, 1.0]))
    thrust_des = rng.uniform(0.0, 2.0, n) * MASS * GRAVITY * rng.choice([0.5, 1.0, 4.0], n)
    thrust_des[rng.random(n) < 0.05] = 0.0
    gain = rng.uniform(0.8, 1.2, (n, 4)) if rng.random() < 0.7 else np.ones((n, 4))
    gain[rng.random(n) < 0.2] = 0.0  # cut motors
    tau = rng.choice([0.0, 0.01, 0.03, 0.2], n)
    return {
        "xmat": xmat, "qvel": qvel, "body_ids": body_ids, "dof_adr": dof_adr,
        "rot_d_t": np.ascontiguousarray(rot_d.transpose(0, 2, 1)), "thrust_des": thrust_des,
        "command": rng.uniform(0.0, F_MAX, (n, 4)), "thrust": rng.uniform(0.0, F_MAX, (n, 4)),
        "gain": gain, "alpha": motor_alpha(0.005, tau),
        "external": rng.normal(0.0, 5.0, (n, 3)) if rng.random() < 0.5 else None,
        "drag": float(rng.choice([0.0, 0.3])), "attitude": bool(rng.random() < 0.8),
    }


def kernel_step(s: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run ``physics_step`` on copies of ``s``: returns xfrc (all rows), command, thrust."""
    n = len(s["body_ids"])
    xfrc = np.full((len(s["xmat"]), 6), 7.0)
    command, thrust = s["command"].copy(), s["thrust"].copy()
    external = np.zeros((n, 3)) if s["external"] is None else s["external"]
    fk.physics_step(s["xmat"], s["qvel"], xfrc, s["body_ids"], s["dof_adr"], s["rot_d_t"].reshape(n, 9),
                    s["thrust_des"], command, thrust, s["gain"], s["alpha"], external, PARAMS, s["attitude"],
                    s["drag"], s["external"] is not None)
    return xfrc, command, thrust


def oracle_step(s: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The old numpy physics step on the same state (xfrc rows of the drones' bodies, command, thrust)."""
    n = len(s["body_ids"])
    v = s["qvel"].reshape(-1, 6)[s["dof_adr"] // 6]
    rot = s["xmat"][s["body_ids"]].reshape(n, 3, 3)
    mixer = oracle.AttitudeMixer(n, INERTIA, K_R, K_OMEGA, ALLOCATION, F_MAX) if s["attitude"] else None
    command, thrust = s["command"].copy(), s["thrust"].copy()
    rows = oracle.physics_step(mixer, s["rot_d_t"], rot, v[:, 3:], v[:, :3], s["thrust_des"], command, thrust,
                               s["gain"], s["alpha"][:, None], oracle.body_wrench_map(ALLOCATION), s["drag"],
                               s["external"])
    return rows, command, thrust


@settings(max_examples=60, deadline=None)
@given(n=SIZES, seed=SEEDS)
def test_physics_step_equals_the_numpy_flight_stack(n, seed):
    s = flight_state(np.random.default_rng(seed), n)
    xfrc, command, thrust = kernel_step(s)
    rows, command_ref, thrust_ref = oracle_step(s)
    np.testing.assert_allclose(command, command_ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(thrust, thrust_ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(xfrc[s["body_ids"]], rows, rtol=0, atol=TOL)
    others = np.setdiff1d(np.arange(len(xfrc)), s["body_ids"])
    assert np.all(xfrc[others] == 7.0)  # only the drones' rows are written
    cut = ~s["gain"].any(axis=1)
    if s["attitude"]:
        assert np.all(command[cut] == 0.0)  # cut motors command nothing; their thrust decays with the lag
    assert np.all(command >= 0.0) and np.all(command <= F_MAX * s["gain"].max(initial=1.0))


@settings(max_examples=30, deadline=None)
@given(n=st.sampled_from([2, 1000]), seed=SEEDS)
def test_physics_step_is_permutation_equivariant(n, seed):
    rng = np.random.default_rng(seed)
    s = flight_state(rng, n)
    perm = rng.permutation(n)
    t = dict(s)
    for key in ("body_ids", "dof_adr", "rot_d_t", "thrust_des", "command", "thrust", "gain", "alpha"):
        t[key] = np.ascontiguousarray(s[key][perm])
    if s["external"] is not None:
        t["external"] = np.ascontiguousarray(s["external"][perm])
    xfrc, command, thrust = kernel_step(s)
    xfrc_p, command_p, thrust_p = kernel_step(t)
    np.testing.assert_array_equal(xfrc_p, xfrc)  # rows are addressed by body id: the same rows, bit for bit
    np.testing.assert_array_equal(command_p, command[perm])
    np.testing.assert_array_equal(thrust_p, thrust[perm])


@settings(max_examples=40, deadline=None)
@given(n=SIZES, seed=SEEDS, limited=st.booleans())
def test_attitude_mixer_equals_oracle(n, seed, limited):
    s = flight_state(np.random.default_rng(seed), n)
    rot = s["xmat"][s["body_ids"]].reshape(n, 3, 3)
    omega = s["qvel"].reshape(-1, 6)[s["dof_adr"] // 6, 3:]
    new, old = (attitude.AttitudeMixer(n, INERTIA, K_R, K_OMEGA, ALLOCATION, F_MAX),
                oracle.AttitudeMixer(n, INERTIA, K_R, K_OMEGA, ALLOCATION, F_MAX))
    out_new, out_old = np.empty((n, 4)), np.empty((n, 4))
    new(s["rot_d_t"], rot, omega, s["thrust_des"], out=out_new)
    old(s["rot_d_t"], rot, omega, s["thrust_des"], out=out_old)
    np.testing.assert_allclose(out_new, out_old, rtol=0, atol=TOL)
    np.testing.assert_allclose(new.wrench(), old.wrench(), rtol=0, atol=TOL)
    rot_d = s["rot_d_t"].transpose(0, 2, 1)
    np.testing.assert_allclose(attitude.attitude_error(rot_d, rot), oracle.attitude_error(rot_d, rot), atol=TOL)
    np.testing.assert_allclose(attitude.attitude_moment(rot_d, rot, omega, INERTIA, K_R, K_OMEGA),
                               oracle.attitude_moment(rot_d, rot, omega, INERTIA, K_R, K_OMEGA), atol=TOL)
    wrench = old.wrench()
    inv = np.linalg.inv(ALLOCATION)
    np.testing.assert_allclose(attitude.mix(wrench, inv, F_MAX), oracle.mix(wrench, inv, F_MAX), atol=TOL)


@settings(max_examples=60, deadline=None)
@given(n=SIZES, seed=SEEDS, name=st.sampled_from(["geometric", "paper"]),
       max_tilt=st.sampled_from([None, 0.3, math.radians(30.0), 1.2]))
def test_converter_equals_oracle(n, seed, name, max_tilt):
    rng = np.random.default_rng(seed)
    acc = accelerations(rng, n)
    yaw = rng.uniform(-10.0, 10.0, n)
    new = converter.get_converter(name)
    old = {"geometric": oracle.accel_to_attitude_thrust, "paper": oracle.paper_accel_to_attitude_thrust}[name]
    rot, thrust = new(acc, yaw, MASS, GRAVITY, max_tilt)
    rot_ref, thrust_ref = old(acc, yaw, MASS, GRAVITY, max_tilt)
    np.testing.assert_allclose(rot, rot_ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(thrust, thrust_ref, rtol=1e-12, atol=TOL)
    np.testing.assert_allclose(converter.limit_tilt(acc, GRAVITY, max_tilt), oracle.limit_tilt(acc, GRAVITY, max_tilt),
                               rtol=1e-12, atol=TOL)
    with np.errstate(invalid="ignore"):  # unlimited free fall: 0/0 -> nan in both (the converters floor the lift)
        paper_ref = oracle.paper_attitude_thrust(acc[:, 0], acc[:, 1], acc[:, 2], yaw, MASS)
    for a, b in zip(converter.paper_attitude_thrust(acc[:, 0], acc[:, 1], acc[:, 2], yaw, MASS), paper_ref,
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=TOL)
    roll, pitch = rng.uniform(-1.5, 1.5, (2, n))
    np.testing.assert_allclose(converter.paper_rotation(roll, pitch, yaw), oracle.paper_rotation(roll, pitch, yaw),
                               atol=TOL)
    perm = rng.permutation(n)  # permutation-equivariant, bit for bit
    rot_p, thrust_p = new(acc[perm], yaw[perm], MASS, GRAVITY, max_tilt)
    np.testing.assert_array_equal(rot_p, rot[perm])
    np.testing.assert_array_equal(thrust_p, thrust[perm])


@settings(max_examples=40, deadline=None)
@given(n=SIZES, seed=SEEDS, name=st.sampled_from(["geometric", "paper"]))
def test_altitude_hold_and_converter_kernel_equals_oracle(n, seed, name):
    rng = np.random.default_rng(seed)
    qpos_adr = 7 * rng.permutation(n + 1)[:n].astype(np.int64)
    dof_adr = 6 * rng.permutation(n + 1)[:n].astype(np.int64)
    qpos, qvel = rng.normal(0.0, 3.0, 7 * (n + 1)), rng.normal(0.0, 3.0, 6 * (n + 1))
    acc_xy = accelerations(rng, n)[:, :2]
    z_ref, yaw = rng.uniform(-2.0, 10.0, n), rng.uniform(-4.0, 4.0, n)
    k_pz, k_dz, max_tilt = 16.0, 5.6, math.radians(30.0)
    rot_d_t, thrust = np.empty((n, 9)), np.empty(n)
    fk.altitude_hold_convert(qpos, qvel, qpos_adr, dof_adr, acc_xy, z_ref, yaw, np.full(n, MASS), k_pz, k_dz,
                             GRAVITY, math.tan(max_tilt), fk.MODES[name], rot_d_t, thrust)
    acc = np.column_stack([acc_xy, k_pz * (z_ref - qpos[qpos_adr + 2]) - k_dz * qvel[dof_adr + 2]])
    old = {"geometric": oracle.accel_to_attitude_thrust, "paper": oracle.paper_accel_to_attitude_thrust}[name]
    rot_ref, thrust_ref = old(acc, yaw, MASS, GRAVITY, max_tilt)
    np.testing.assert_allclose(rot_d_t.reshape(n, 3, 3), rot_ref.transpose(0, 2, 1), rtol=0, atol=TOL)
    np.testing.assert_allclose(thrust, thrust_ref, rtol=1e-12, atol=TOL)
    ahead = fk.lowest_ahead(qpos, qvel, qpos_adr, dof_adr, 0.04)
    # to TOL, not bit for bit: LLVM may fuse the kernel's multiply-add (one rounding where numpy does two)
    assert ahead == pytest.approx(qpos[qpos_adr + 2].min() + min(qvel[dof_adr + 2].min(), 0.0) * 0.04, rel=0, abs=TOL)


@settings(max_examples=40, deadline=None)
@given(n=SIZES, seed=SEEDS)
def test_crash_flags_equal_the_numpy_test(n, seed):
    rng = np.random.default_rng(seed)
    qpos_adr = 7 * rng.permutation(n + 1)[:n].astype(np.int64)
    dof_adr = 6 * rng.permutation(n + 1)[:n].astype(np.int64)
    body_adr = rng.permutation(n + 1)[:n].astype(np.int64)
    qpos, qvel = rng.normal(0.0, 1.0, 7 * (n + 1)), rng.normal(0.0, 3.0, 6 * (n + 1))
    qpos[qpos_adr + 2] = rng.uniform(-0.5, 2.0, n)  # around the crash height
    xmat = rotations(rng, n + 1).reshape(n + 1, 9)  # uniform: about half upside down
    for values, adr, width in ((qpos, qpos_adr, 3), (qvel, dof_adr, 3)):
        bad = rng.random(n) < 0.1
        values[adr[bad] + rng.integers(0, width, bad.sum())] = rng.choice([np.nan, np.inf, -np.inf], bad.sum())
    xmat[body_adr[rng.random(n) < 0.05], 8] = np.nan  # NaN attitude: not "upside down" (as the numpy test)
    airborne = rng.random(n) < 0.5
    out = np.empty(n, dtype=bool)
    fk.crash_flags(qpos, qvel, xmat, qpos_adr, dof_adr, body_adr, airborne, 0.3, out)
    p, v = qpos[qpos_adr[:, None] + np.arange(3)], qvel[dof_adr[:, None] + np.arange(3)]
    expected = oracle.crash_flags(p, v, xmat[body_adr].reshape(n, 3, 3), airborne, 0.3)
    np.testing.assert_array_equal(out, expected)
    if n > 100:
        assert 0 < expected.sum() < n  # both outcomes drawn


def oracle_control_step(swarm: QuadrotorSwarm, data: mujoco.MjData, state: dict, acc_xy: np.ndarray,
                        z_ref: np.ndarray) -> None:
    """The old numpy control step (altitude hold, converter, attitude loop, lag, wrench) on ``data``."""
    n, c = swarm.n, swarm.config
    ids, q0, v0 = swarm.body_ids, swarm._qpos_index, swarm._dof_index
    acc = np.column_stack([acc_xy, c.k_pz * (z_ref - data.qpos[q0 + 2]) - c.k_dz * data.qvel[v0 + 2]])
    convert = {"geometric": oracle.accel_to_attitude_thrust, "paper": oracle.paper_accel_to_attitude_thrust}
    rot_d, thrust_des = convert[c.converter](acc, 0.0, swarm.mass, GRAVITY, c.max_tilt)
    rot_d_t = np.ascontiguousarray(rot_d.transpose(0, 2, 1))
    gain = None if np.all(state["gain"] == 1.0) else state["gain"]
    for _ in range(swarm.n_substeps):
        v = data.qvel.reshape(-1, 6)[v0 // 6]
        rows = oracle.physics_step(state["mixer"], rot_d_t, data.xmat[ids].reshape(n, 3, 3), v[:, 3:], v[:, :3],
                                   thrust_des, state["command"], state["thrust"], gain, state["alpha"],
                                   state["body_map"], c.drag_coefficient, state["external"])
        data.xfrc_applied[ids] = rows
        mujoco.mj_step2(swarm.model, data)
        mujoco.mj_step1(swarm.model, data)


@pytest.mark.parametrize("converter_name", ["geometric", "paper"])
def test_swarm_control_steps_equal_the_numpy_flight_stack(converter_name):
    """A real swarm with a cut motor, wind, drag and randomised vehicles flies as the numpy stack did."""
    n = 6
    swarm = QuadrotorSwarm(FlightConfig(n_drones=n, converter=converter_name, drag_coefficient=0.2))
    rng = np.random.default_rng(7)
    tau = rng.uniform(0.0, 0.05, n)
    tau[0] = 0.0
    scale = rng.uniform(0.9, 1.1, (n, 4))
    inertias = np.diag(swarm.inertia) * rng.uniform(0.9, 1.1, (n, 3))
    swarm.set_vehicle_parameters(masses=rng.uniform(1.2, 1.4, n), inertias=inertias, thrust_scale=scale,
                                 motor_time_constants=tau)
    positions = np.column_stack([rng.uniform(-5, 5, (n, 2)), np.full(n, 3.0)])
    swarm.reset(positions)
    swarm.external_force = rng.normal(0.0, 2.0, (n, 3))
    swarm.disable([2])
    data = copy.copy(swarm.data)
    gain = scale.copy()
    gain[2] = 0.0
    state = {"mixer": oracle.AttitudeMixer(n, swarm.inertia, *swarm.attitude_gains, swarm.allocation,
                                           swarm.max_rotor_thrust),
             "command": swarm.rotor_thrusts(), "thrust": swarm.rotor_thrusts(), "gain": gain,
             "alpha": motor_alpha(swarm.physics_dt, tau)[:, None], "body_map": oracle.body_wrench_map(swarm.allocation),
             "external": swarm.external_force}
    z_ref = np.full(n, 4.0)
    for step in range(40):
        acc_xy = rng.normal(0.0, 2.0, (n, 2))
        swarm.step_acceleration(acc_xy, z_ref)
        oracle_control_step(swarm, data, state, acc_xy, z_ref)
        np.testing.assert_allclose(swarm.data.qpos, data.qpos, rtol=0, atol=1e-9, err_msg=f"step {step}")
        np.testing.assert_allclose(swarm.data.qvel, data.qvel, rtol=0, atol=1e-8, err_msg=f"step {step}")
        np.testing.assert_allclose(swarm.rotor_thrusts(), state["thrust"], rtol=0, atol=1e-9)
    assert swarm.positions()[2, 2] < 2.0  # the cut drone fell


CACHE_PROBE = """
import json, sys
import flight_kernels as fk
assert fk.__file__.startswith(sys.argv[1]), fk.__file__
said = []
fk.warm_up(said.append)
print(json.dumps({"said": said, "cache": fk.physics_step._cache._cache_path,
                  "cached": all(fk.cached_on_disk(k) for k in fk.FLIGHT_KERNELS)}))
"""


def read_only_command(folder: Path, argv: list[str]) -> list[str] | None:
    """``argv`` run with ``folder`` read-only: as is for a normal user (chmod), under a read-only bind mount
    in a private mount namespace for root (who ignores file modes); None when neither is possible."""
    if os.geteuid() != 0:
        return argv
    unshare = shutil.which("unshare")
    if unshare is None:
        return None
    probe = subprocess.run([unshare, "-m", "sh", "-c", f"mount --bind -o ro '{folder}' '{folder}'"],
                           capture_output=True, check=False)
    if probe.returncode != 0:
        return None
    quoted = " ".join(f"'{a}'" for a in argv)
    return [unshare, "-m", "sh", "-c", f"mount --bind -o ro '{folder}' '{folder}' && exec {quoted}"]


def test_kernels_cache_in_a_user_directory_when_the_package_is_read_only(tmp_path):
    """A read-only install: numba falls back to its user-wide cache directory, and a second process loads it.

    The kernels module is copied into a read-only folder and imported from there by two fresh processes with
    their own home (so numba's user cache starts empty): the first compiles, says so and caches under the
    home; the second loads the cache without a word; nothing is written next to the module.
    """
    folder = tmp_path / "site"
    folder.mkdir()
    shutil.copy(fk.__file__, folder / "flight_kernels.py")
    home = tmp_path / "home"
    home.mkdir()
    command = read_only_command(folder, [sys.executable, "-c", CACHE_PROBE, str(folder)])
    if command is None:
        pytest.skip("running as root without mount namespaces: cannot make a folder read-only")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), PYTHONPATH=str(folder))
    (folder / "flight_kernels.py").chmod(0o444)
    folder.chmod(0o555)
    try:
        runs = [subprocess.run(command, env=env, capture_output=True, text=True, timeout=600, check=False)
                for _ in range(2)]
    finally:
        folder.chmod(0o755)
    results = []
    for run in runs:
        assert run.returncode == 0, run.stderr
        results.append(json.loads(run.stdout.strip().splitlines()[-1]))
    cold, warm = results
    assert Path(cold["cache"]).is_relative_to(home) and cold["cache"] == warm["cache"]
    assert len(cold["said"]) == 1 and "compiling" in cold["said"][0] and cold["cached"]
    assert warm["said"] == [] and warm["cached"]  # loaded from the user cache, silently
    assert list(Path(cold["cache"]).glob("flight_kernels.physics_step-*.nbc"))
    assert sorted(p.name for p in folder.iterdir()) == ["flight_kernels.py"]  # nothing written beside it
