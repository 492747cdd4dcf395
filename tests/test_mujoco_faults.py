"""Robustness of the MuJoCo swarm: motor failures mid-flight, wind with gusts, per-drone vehicle randomisation
(issue 6, MuJoCo half; the point-mass half is tests/test_robustness.py)."""

import math

import numpy as np
import pytest

from herdsim.controllers.comms import CommsParams, LossyNegotiator
from herdsim.controllers.converter import GRAVITY
from herdsim.envs.benchmark.faults import FailureSchedule, FaultConfig
from herdsim.envs.flight import FlightMission, MissionConfig
from herdsim.envs.pettingzoo_env import parallel_env
from herdsim.envs.physics.disturbances import VehicleRandomization, WindConfig, WindField, apply_vehicles
from herdsim.envs.physics.quadrotor import FlightConfig, QuadrotorSwarm, build_model

FAIL_AT = 15.0


def hovering(n: int, altitude: float = 20.0, spacing: float = 5.0, **flight) -> QuadrotorSwarm:
    swarm = QuadrotorSwarm(FlightConfig(n_drones=n, **flight))
    xy = spacing * np.column_stack([np.arange(n) % 5, np.arange(n) // 5])
    swarm.reset(np.column_stack([xy, np.full(n, altitude)]))
    return swarm


# --- motor failures -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def failure_flight():
    """50 drones aggregating at 20 m; 10 % (5 random drones) lose their motors at 15 s; 30 s in all."""
    config = MissionConfig(flight="aggregate", seconds=30.0,
                           faults=FaultConfig(failure_fraction=0.1, failure_time=FAIL_AT))
    mission = FlightMission(config)
    return mission, mission.run()


def test_drones_with_motors_out_fall_to_the_ground(failure_flight):
    mission, log = failure_flight
    failed = ~mission.alive
    assert failed.sum() == 5 and log.summary["failed"] == 5
    z = np.array([p[:, 2] for p in log.positions])
    t = np.array(log.times)
    assert np.all(z[t < FAIL_AT - 1e-9] > 19.9)  # all flying until the failure
    assert np.all(z[-1, failed] < 1.0)  # measured: 0.07 m, standing on the floor
    assert np.all(mission.swarm.rotor_thrusts()[failed] < 1e-6)
    np.testing.assert_array_equal(mission.swarm.enabled, ~failed)


def test_survivors_stay_one_swarm_without_collisions(failure_flight):
    _, log = failure_flight
    s = log.summary
    assert s["components_max_after_climb"] == 1  # the 45 survivors (metrics cover them only)
    assert s["collisions"] == 0 and s["crashed"] == 0
    assert s["min_distance_3d_after_climb"] > 1.0  # measured 1.50 m
    assert s["altitude_min_after_climb"] > 19.9 and s["altitude_max_after_climb"] < 20.1
    assert log.series("failed")[-1] == 5


def test_negotiation_goes_on_among_the_survivors(failure_flight):
    mission, log = failure_flight
    centre = mission.centre  # the survivors' estimates of the core's negotiation
    assert centre.p_hat.shape == (45, 2)
    assert log.series("negotiation_pos_error")[-1] < 1e-3  # one agreed centre (measured < 1e-6 m)
    assert np.abs(centre.v_hat).max() < 1e-3
    assert log.summary["m1_final"] < 0.12  # the holes close: uniform again (measured 0.072)


def test_failures_before_the_law_starts_leave_it_the_survivors():
    """Drones 0 and 1 fail at t = 0 of the aggregate flight: the law never sees them."""
    config = MissionConfig(n_drones=8, flight="aggregate", seconds=1.0,
                           faults=FaultConfig(failures=FailureSchedule.at(0.0, [0, 1])))
    mission = FlightMission(config)
    log = mission.run()
    assert mission.centre.p_hat.shape == (6, 2)
    assert log.rows[0]["failed"] == 2 and log.summary["crashed"] == 0


def test_disabled_drone_falls_freely_and_reset_restores_it():
    swarm = hovering(3)
    z0 = swarm.positions()[:, 2]
    swarm.disable(np.array([False, True, False]))
    for _ in range(50):  # 1 s
        swarm.step_acceleration(np.zeros((3, 2)), z0)
    fall = z0 - swarm.positions()[:, 2]
    lag = swarm.config.motor_time_constant  # the thrust decays with the motor lag (measured: 4.67 m)
    assert 0.5 * GRAVITY * (1.0 - 2 * lag) ** 2 < fall[1] < 0.5 * GRAVITY * 1.0**2 + 0.03  # + semi-implicit Euler
    np.testing.assert_allclose(fall[[0, 2]], 0.0, atol=1e-3)
    swarm.reset(np.column_stack([np.zeros((3, 2)), z0]))
    assert swarm.enabled.all()


def test_mission_fault_config_reaches_the_controller():
    """A FaultConfig with a lossy network installs the lossy negotiator in the flight's core."""
    mission = FlightMission(MissionConfig(n_drones=4, faults=FaultConfig(comms=CommsParams(loss=0.2))))
    mission.reset()
    assert isinstance(mission.core.negotiator, LossyNegotiator)


def test_too_many_failures_are_refused():
    faults = FaultConfig(failures=FailureSchedule.at(5.0, range(7)))
    with pytest.raises(ValueError, match="fewer than 2 of 8"):
        FlightMission(MissionConfig(n_drones=8, faults=faults))


# --- wind -----------------------------------------------------------------------------------------------
def test_external_force_reaches_the_bodies():
    """Motors off, an external force carrying the weight plus 1 N along +x: v_x = t / m, no sink."""
    swarm = hovering(2)
    swarm.reset(swarm.positions(), airborne=False)  # rotors stopped (above the floor: not raised)
    swarm.disable(np.ones(2, dtype=bool))
    force = np.zeros((2, 3))
    force[:, 2] = swarm.mass * GRAVITY
    force[0, 0] = 1.0
    swarm.external_force = force
    for _ in range(50):
        swarm.step_rotor_thrusts(np.zeros((2, 4)))
    v = swarm.velocities()
    assert v[0, 0] == pytest.approx(1.0 / swarm.mass, rel=1e-3)
    assert abs(v[1, 0]) < 1e-9 and np.abs(v[:, 2]).max() < 1e-6
    swarm.external_force = None
    assert swarm.external_force is None


def test_gusts_have_the_configured_spread_and_correlation_time():
    """400 drones, 120 s: σ per axis within 3 %, autocorrelation at τ and 2τ within 0.03 of e^-1, e^-2."""
    sigma, tau, dt = np.array([1.0, 0.6, 0.3]), 2.0, 0.02
    wind = WindField(WindConfig(mean=(2.0, -1.0, 0.0), gust_sigma=tuple(sigma), gust_time_constant=tau), 400, dt)
    wind.reset(np.random.default_rng(7))
    series = np.array([wind.velocity.copy()] + [wind.step().copy() for _ in range(round(120.0 / dt))])
    gust = series - np.array([2.0, -1.0, 0.0])
    np.testing.assert_allclose(gust.std(axis=(0, 1)), sigma, rtol=0.03)
    np.testing.assert_allclose(gust[0].std(axis=0), sigma, rtol=0.12)  # stationary from the first instant
    np.testing.assert_allclose(gust.mean(axis=(0, 1)), 0.0, atol=0.05)
    unit = gust / sigma
    for lag_s, expect in ((tau, math.exp(-1.0)), (2 * tau, math.exp(-2.0))):
        lag = round(lag_s / dt)
        assert np.mean(unit[lag:] * unit[:-lag]) == pytest.approx(expect, abs=0.03)


def test_gust_correlation_between_drones():
    """correlation ρ = 0.6: the spread across drones at one instant is sqrt(1 − ρ) σ (the shared part cancels)."""
    wind = WindField(WindConfig(gust_sigma=(1.0, 1.0, 1.0), correlation=0.6), 500, 0.02)
    wind.reset(np.random.default_rng(3))
    across = np.mean([wind.step().std(axis=0, ddof=1) ** 2 for _ in range(500)])
    assert across == pytest.approx(0.4, rel=0.05)
    again = WindField(WindConfig(gust_sigma=(1.0, 1.0, 1.0), correlation=0.6), 500, 0.02)
    again.reset(np.random.default_rng(3))
    first = again.step()
    wind.reset(np.random.default_rng(3))
    np.testing.assert_array_equal(wind.step(), first)  # seeded: the same realisation


def test_shepherding_swarm_holds_together_in_wind_and_gusts():
    """2 m/s wind (0.7 N drag) with 1 m/s gusts (τ = 2 s), independent per drone, 50 drones for 30 s."""
    wind = WindConfig(mean=(2.0, 0.0, 0.0), gust_sigma=(1.0, 1.0, 0.5), gust_time_constant=2.0)
    mission = FlightMission(MissionConfig(flight="aggregate", seconds=30.0, wind=wind))
    log = mission.run()
    s = log.summary
    assert s["altitude_min_after_climb"] > 19.75 and s["altitude_max_after_climb"] < 20.25  # measured ±0.04 m
    assert s["components_max_after_climb"] == 1 and s["collisions"] == 0 and s["crashed"] == 0
    assert s["m1_final"] < 0.12
    drift = log.positions[-1][:, 0].mean() - log.positions[0][:, 0].mean()
    assert drift > 1.0  # the wind does push the swarm downwind (measured 2.4 m)


# --- vehicle randomisation -----------------------------------------------------------------------------
RANDOM = VehicleRandomization(mass=(0.97, 1.03), inertia=(0.8, 1.2), thrust=(0.98, 1.02),
                              motor_time_constant=(0.5, 1.5))


def test_randomised_vehicles_hover_with_the_predicted_offset():
    """Masses within the range, all different; hover settles within 5 cm (the altitude PD's offset
    Δz = (1 − m / (m_0 k̄)) g / k_pz, matched to 5 mm)."""
    swarm = hovering(20)
    sample = RANDOM.sample(20, np.random.default_rng(0))
    apply_vehicles(swarm, sample)
    nominal = build_model(20, swarm.config).body_mass[swarm.body_ids]
    ratio = swarm.masses / nominal
    assert np.all((ratio >= 0.97) & (ratio <= 1.03)) and np.unique(ratio).size == 20
    z0 = swarm.positions()[:, 2]
    swarm.reset(swarm.positions())  # the parameters survive a reset
    np.testing.assert_array_equal(swarm.masses / nominal, ratio)
    for _ in range(300):  # 6 s
        swarm.step_acceleration(np.zeros((20, 2)), z0)
    error = swarm.positions()[:, 2] - z0
    predicted = (1.0 - sample.mass / sample.thrust.mean(axis=1)) * GRAVITY / swarm.config.k_pz
    assert np.abs(error).max() < 0.05
    np.testing.assert_allclose(error, predicted, atol=0.005)
    apply_vehicles(swarm, sample)  # absolute, so applying twice changes nothing
    np.testing.assert_array_equal(swarm.masses / nominal, ratio)


def test_randomised_swarm_flies_the_aggregate_flight():
    mission = FlightMission(MissionConfig(n_drones=20, flight="aggregate", seconds=15.0, vehicles=RANDOM))
    s = mission.run().summary
    assert s["altitude_min_after_climb"] > 19.9 and s["altitude_max_after_climb"] < 20.1
    assert s["components_max_after_climb"] == 1 and s["collisions"] == 0


def test_env_redraws_vehicles_and_wind_per_episode():
    penv = parallel_env(backend="mujoco", n_drones=4, episode_seconds=0.2,
                        vehicles=VehicleRandomization(mass=(0.9, 1.1)),
                        wind=WindConfig(mean=(1.0, 0.0, 0.0), gust_sigma=(0.5, 0.5, 0.0)))
    backend = penv.core.backend

    def episode(seed):
        penv.reset(seed=seed)
        masses = backend.swarm.masses
        while penv.agents:
            penv.step({a: np.zeros(2, np.float32) for a in penv.agents})
        return masses, backend.swarm.positions()

    (m0, p0), (m1, _), (m0_again, p0_again) = episode(0), episode(1), episode(0)
    assert not np.allclose(m0, m1) and np.all((m0 > 0.9 * 1.325 - 1e-9) & (m0 < 1.1 * 1.325 + 1e-9))
    np.testing.assert_array_equal(m0, m0_again)
    np.testing.assert_array_equal(p0, p0_again)  # wind gusts from the episode's generator: reproducible
    assert np.abs(backend.swarm.external_force[:, 0]).min() > 0.0


@pytest.mark.slow
def test_soak_benchmark_passes_on_a_short_flight(capsys):
    """The soak script end to end on 2 simulated minutes (the hour-long run is `python -m herdsim.scripts.soak`)."""
    from herdsim.scripts.soak import main

    assert main(["--drones", "20", "--seconds", "120", "--window", "40", "--wind", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n| 40 |") + out.count("\n| 80 |") + out.count("\n| 120 |") == 3
    assert "verdict: PASS" in out and "FAIL" not in out
