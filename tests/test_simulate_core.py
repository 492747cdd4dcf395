"""``study.simulate`` runs through the one swarm core: the same numbers as a law stepped on point masses
(bit for bit), and the core's study options (start layout and informed mask, no terminations, unclipped
actions, the negotiation-first phase, faults as config fields) behave as documented."""

import subprocess
import sys

import numpy as np
import pytest

from herdsim.controllers.base import SwarmState
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.negotiation import NegotiationParams, Negotiator
from herdsim.controllers.olfati import OlfatiController
from herdsim.controllers.policies import ShepherdingPolicy
from herdsim.controllers.registry import make_controller
from herdsim.controllers.sensing import SensingParams
from herdsim.controllers.shepherding import ShepherdingController
from herdsim.envs.benchmark.faults import FailureSchedule, FaultConfig
from herdsim.envs.benchmark.scenarios import StraightLine, from_positions, make_scenario
from herdsim.envs.benchmark.tasks import TerminationParams
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.physics.pointmass import PointMassSwarm
from herdsim.envs.study import centre_target, simulate
from herdsim.envs.swarm_env import SwarmEnvConfig

DT = 0.01


def stepped_alone(scenario, controller, seconds: float, every: int = 10) -> dict[str, np.ndarray]:
    """The law stepped on point masses by hand (the study's former runner): positions and estimates at
    every ``every``-th step, the clock adding dt per step."""
    swarm = PointMassSwarm(scenario.positions, scenario.velocities, DT)
    controller.reset(swarm.state(), informed=scenario.informed, reference=scenario.reference)
    out = {"positions": [swarm.positions.copy()], "p_hat": []}
    for k in range(1, round(seconds / DT) + 1):
        swarm.step(controller(swarm.state(), DT))
        if k % every == 0:
            out["positions"].append(swarm.positions.copy())
            centre = getattr(controller, "centre", None)
            if centre is not None:
                out["p_hat"].append(centre.p_hat.copy())
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize(("case", "method", "seconds"), [
    ("case1", "shepherding", 8.0), ("track", "shepherding", 4.0), ("case2", "olfati", 4.0),
    ("case1", "earlier_law", 4.0),
])
def test_simulate_is_the_law_stepped_alone_bit_for_bit(case, method, seconds):
    scenario = make_scenario(case, seed=0)
    traj = simulate(scenario, make_controller(method), duration=seconds, record_every=10)
    expect = stepped_alone(scenario, make_controller(method), seconds)
    np.testing.assert_array_equal(traj.positions, expect["positions"])
    if method == "shepherding":
        np.testing.assert_array_equal(traj.p_hat[1:], expect["p_hat"])
        np.testing.assert_array_equal(traj.p_hat[0], scenario.positions)  # p̂(0) = p(0)
    else:
        assert traj.p_hat is None and traj.herding is None
    assert np.abs(traj.velocities).max() > 0.1  # it moved


def test_the_study_records_what_the_step_acted_on():
    """Each row pairs the state at t with the estimates the law used for the step that ended at t; the
    metrics are those of the recorded arrays."""
    from herdsim.envs.benchmark import metrics

    scenario = make_scenario("track", seed=0)
    traj = simulate(scenario, ShepherdingController(), duration=2.0, record_every=50)
    k = -1
    p_ref, v_ref = centre_target(scenario, traj.times[k])
    snap = metrics.snapshot(traj.positions[k], traj.velocities[k], scenario.r_s, herding=traj.herding[k],
                            p_hat=traj.p_hat[k], v_hat=traj.v_hat[k], p_ref=p_ref, v_ref=v_ref)
    for key, value in snap.items():
        assert traj.metrics[key][k] == pytest.approx(value, nan_ok=True)
    np.testing.assert_allclose(traj.times, np.arange(5) * 0.5, atol=1e-12)


def test_shepherding_policy_from_state_is_the_controller_exactly():
    config = SwarmEnvConfig(n_drones=20, task="track", negotiation=NegotiationParams(substeps=10),
                            control_rate_hz=100.0)
    core = SingleWorldCore(config)
    obs, _ = core.reset(np.random.default_rng(3))
    policy, controller = ShepherdingPolicy(from_state=True), ShepherdingController(negotiation=config.negotiation)
    view = core.view()
    controller.reset(SwarmState(view.positions, view.velocities, 0.0), informed=view.informed,
                     reference=view.reference)
    for _ in range(100):
        view = core.view()
        expected = controller(SwarmState(view.positions, view.velocities, view.time), view.dt)
        actions = policy(obs, view)
        assert actions.dtype == np.float64
        np.testing.assert_array_equal(actions[core.alive], expected[core.alive])
        obs = core.step(actions).obs
    assert np.abs(expected).max() > 0.5


def test_from_state_needs_the_full_view():
    core = SingleWorldCore(SwarmEnvConfig(n_drones=10, sensing=SensingParams(position_noise=0.1)))
    obs, _ = core.reset(np.random.default_rng(0))
    assert core.view().los is None  # noisy sensing: the sectors come from measurements the view lacks
    with pytest.raises(ValueError, match="from_state"):
        ShepherdingPolicy(from_state=True)(obs, core.view())
    with pytest.raises(ValueError, match="SwarmView"):
        ShepherdingPolicy(from_state=True)(obs)


def test_initialise_is_one_option_and_zero_time_is_an_error():
    scenario = make_scenario("case1", seed=0)
    with pytest.raises(ValueError, match="init_time > 0"):
        simulate(scenario, ShepherdingController(), duration=0.1, initialise=True)
    with pytest.raises(ValueError, match="no negotiation"):
        simulate(scenario, OlfatiController(), duration=0.1, initialise=True)
    params = NegotiationParams(init_time=20.0, init_tolerance=0.01)
    traj = simulate(scenario, ShepherdingController(negotiation=params), duration=0.5, initialise=True)
    assert 0.0 < traj.info["init_seconds"] < 20.0  # stopped once the estimates agreed
    spread = np.ptp(traj.p_hat[0], axis=0)
    assert np.linalg.norm(spread) < 0.01
    # without asking, an init_time in the gains runs nothing
    plain = simulate(scenario, ShepherdingController(negotiation=params), duration=0.5)
    np.testing.assert_array_equal(plain.p_hat[0], scenario.positions)
    assert "init_seconds" not in plain.info


def test_faults_are_core_fields_not_patched_into_the_controller():
    faults = FaultConfig(failures=FailureSchedule.at(0.5, [2]), comms=CommsParams(loss=0.2))
    fields = faults.env_fields()
    assert fields["failures"] is faults.failures and fields["comms"] is faults.comms and fields["sensing"] is None
    assert FaultConfig().env_fields() == {"failures": None, "comms": None, "sensing": None}
    assert FaultConfig(comms=CommsParams(), sensing=SensingParams()).env_fields()["comms"] is None
    assert not hasattr(FaultConfig, "equip")
    controller = ShepherdingController()
    traj = simulate(make_scenario("case1", seed=0), controller, duration=1.0, faults=faults)
    assert type(controller.negotiator) is Negotiator  # untouched: the core owns the radio
    assert traj.alive[-1].sum() == 9 and not traj.alive[-1][2]
    with pytest.raises(ValueError, match="faults=FaultConfig"):
        simulate(make_scenario("case1", seed=0), ShepherdingController(sensing=object()), duration=0.1)


def test_simulate_refuses_starts_the_core_cannot_take():
    p = make_scenario("case1", seed=0).positions
    moving = from_positions(p, velocities=np.ones_like(p))
    with pytest.raises(ValueError, match="at rest"):
        simulate(moving, ShepherdingController(), duration=0.1)
    line = from_positions(p, reference=StraightLine(p.mean(axis=0), [1.0, 0.0]))
    with pytest.raises(ValueError, match="StraightThenCircle"):
        simulate(line, ShepherdingController(), duration=0.1)
    flat = from_positions(np.column_stack([p, np.zeros(len(p))]))
    with pytest.raises(ValueError, match="planar"):
        simulate(flat, ShepherdingController(), duration=0.1)


def test_terminations_off_keep_every_drone_and_clip_off_passes_the_law():
    positions = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])
    push = np.array([[-60.0, 0.0], [60.0, 0.0], [0.0, 60.0]])  # far beyond ±4 m/s²
    for enabled in (True, False):
        config = SwarmEnvConfig(n_drones=3, positions=positions, control_rate_hz=100.0, clip_actions=False,
                                termination=TerminationParams(arena_radius=10.0, enabled=enabled))
        core = SingleWorldCore(config)
        core.reset(np.random.default_rng(0))
        step = core.step(push)
        np.testing.assert_allclose(core.batch.velocities[0, :, :2], push * 0.01)  # unclipped
        for _ in range(60):
            if step.ended:
                break
            step = core.step(push)
        assert core.alive.all() != enabled  # out of the arena ends them only with terminations on
    clipped = SingleWorldCore(SwarmEnvConfig(n_drones=3, positions=positions, control_rate_hz=100.0))
    clipped.reset(np.random.default_rng(0))
    clipped.step(push)
    np.testing.assert_allclose(np.abs(clipped.batch.velocities[0, :, :2]).max(), 4.0 * 0.01)


def test_study_config_fields_are_validated():
    with pytest.raises(ValueError, match="clip_actions"):
        SwarmEnvConfig(backend="mujoco", n_drones=4, clip_actions=False)
    with pytest.raises(ValueError, match="clip_actions"):
        SwarmEnvConfig(clip_actions="no")
    with pytest.raises(ValueError, match=r"TerminationParams\.enabled"):
        TerminationParams(enabled=1)
    with pytest.raises(ValueError, match="no reference"):
        SwarmEnvConfig(n_drones=3, informed=np.array([True, False, False]))
    with pytest.raises(ValueError, match=r"\(n_drones,\)"):
        SwarmEnvConfig(n_drones=3, task="track", informed=np.array([1, 0, 0]))
    with pytest.raises(ValueError, match="at least one"):
        SwarmEnvConfig(n_drones=3, task="track", informed=np.zeros(3, dtype=bool))
    mask = np.array([False, True] + [False] * 8)
    core = SingleWorldCore(SwarmEnvConfig(n_drones=10, task="track", informed=mask))
    core.reset(np.random.default_rng(5))
    np.testing.assert_array_equal(core.episode.informed, mask)


def test_figures_do_not_import_repro():
    code = "import sys, herdsim.scripts.figures; assert 'herdsim.scripts.repro' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_repro_starts_from_a_layout_file(tmp_path, capsys):
    import json

    from herdsim.scripts.cli import main

    start = make_scenario("case1", seed=4).positions
    path = tmp_path / "start.csv"
    np.savetxt(path, start, delimiter=",", header="x,y", comments="")
    out = tmp_path / "rp"
    argv = ["repro", "--layout", str(path), "--methods", "shepherding", "--no-track", "--no-figures",
            "--seconds", "1", "--out", str(out)]
    assert main(argv) == 0
    row = json.loads((out / "metrics.json").read_text())["runs"][0]
    assert row["case"] == "layout" and row["n"] == len(start)
    traj = simulate(from_positions(start), ShepherdingController(), duration=1.0)
    assert row["m2"] == traj.final_metrics()["m2"]
    capsys.readouterr()
    far = tmp_path / "far.npy"
    np.save(far, np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 3.0]]))
    try:
        code = main([*argv[:2], str(far), *argv[3:-1], str(tmp_path / "rp2")])
    except SystemExit as stop:
        code = stop.code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2 and len(err) == 1 and "--layout" in err[0] and "connected" in err[0], err


def test_the_study_clock_sums_dt_and_the_default_lands_on_the_grid():
    with pytest.raises(ValueError, match="clock"):
        SwarmEnvConfig(clock="wall")
    times = {}
    for clock in ("steps", "sum"):
        core = SingleWorldCore(SwarmEnvConfig(n_drones=4, control_rate_hz=100.0, clock=clock))
        core.reset(np.random.default_rng(0))
        for _ in range(500):
            core.step(np.zeros((4, 2)))
        times[clock] = core.time
    assert times["steps"] == 5.0
    total = 0.0
    for _ in range(500):
        total += 0.01
    assert times["sum"] == total != 5.0
