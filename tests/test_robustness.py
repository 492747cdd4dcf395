"""Robustness beyond the paper's assumptions (point-mass backend): drone failures, an imperfect network for
the negotiation protocol, imperfect sensing, and the validation of their configurations."""

import json

import numpy as np
import pytest
from conftest import hex_lattice
from scipy.spatial.distance import pdist

from herdsim.controllers.base import as_state
from herdsim.controllers.comms import CommsParams, LossyNegotiator, bandwidth_mask
from herdsim.controllers.graph import metric_graph
from herdsim.controllers.negotiation import NegotiationParams, Negotiator, velocity_gain
from herdsim.controllers.olfati import OlfatiController
from herdsim.controllers.sensing import SensingModel, SensingParams, in_field_of_view
from herdsim.controllers.shepherding import ShepherdingController
from herdsim.envs.benchmark import metrics
from herdsim.envs.benchmark.faults import FailureEvent, FailureSchedule, FaultConfig, random_failures
from herdsim.envs.benchmark.scenarios import StraightLine, make_scenario
from herdsim.envs.study import Trajectory, simulate

DT = 0.01


def lattice(rng, rings=4):
    """61 robots (4 rings), jittered hexagonal lattice at 3 m: connected, up to 24 neighbours each."""
    p = hex_lattice(rings, 3.0)
    return p + rng.uniform(-0.5, 0.5, p.shape)


def consensus_error(p_hat: np.ndarray) -> float:
    """max_ij ‖p̂_i − p̂_j‖, metres."""
    return float(pdist(p_hat).max())


def negotiate(positions, comms, seconds, seed=0, tol=None):
    """Run a LossyNegotiator on the frozen metric graph; return it, or the time to reach ``tol``."""
    neg = LossyNegotiator(comms=comms, rng=np.random.default_rng(seed))
    neg.reset(positions)
    graph = metric_graph(positions, 8.4)
    for k in range(round(seconds / DT)):
        neg.step(graph, k * DT, DT)
        if tol is not None and consensus_error(neg.centre.p_hat) < tol:
            return (k + 1) * DT
    return np.inf if tol is not None else neg


# ------------------------------------------------------------------------------------------------
# network
# ------------------------------------------------------------------------------------------------


def test_ideal_network_is_exactly_the_negotiator(rng):
    """loss 0, no delay, no bandwidth limit: same estimates as Negotiator to 1e-12, free and tracking,
    with a graph that changes between control steps (edges matched by (i, j))."""
    p = lattice(rng)
    moved = p + rng.normal(0.0, 0.3, p.shape)
    graphs = [metric_graph(p, 8.4), metric_graph(p, 6.0), metric_graph(moved, 8.4)]
    informed = np.zeros(len(p), dtype=bool)
    informed[::5] = True
    for kwargs in ({}, {"informed": informed, "reference": StraightLine([0.0, 0.0], [1.0, 0.5])}):
        ideal, lossy = Negotiator(), LossyNegotiator(comms=CommsParams(), rng=np.random.default_rng(0))
        ideal.reset(p, **kwargs)
        lossy.reset(p, **kwargs)
        for k in range(300):
            g = graphs[(k // 7) % 3]
            ideal.step(g, k * DT, DT)
            lossy.step(g, k * DT, DT)
        for name in ("p_hat", "v_hat", "a_hat"):
            got, expect = getattr(lossy.centre, name), getattr(ideal.centre, name)
            np.testing.assert_allclose(got, expect, rtol=0, atol=1e-12)


def test_delay_matches_a_naive_delayed_consensus():
    """A fixed delay of L sub-steps: robot i uses x_j(s − L) (x = p̂, v̂, â), its own x_i(s) — checked
    against a loop written from the definition on a 3-robot chain."""
    p = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.5]])
    graph = metric_graph(p, 3.5)  # chain 0 – 1 – 2
    params = NegotiationParams()
    lag, h = 7, DT / params.substeps
    neg = LossyNegotiator(params, CommsParams(delay=lag * h), np.random.default_rng(0))
    neg.reset(p)
    for k in range(30):
        neg.step(graph, k * DT, DT)
    x = np.hstack([p, np.zeros((3, 4))])  # (p̂, v̂, â)
    history = [x.copy()] * (lag + 1)  # before t0 everybody broadcast the initial estimate
    neighbours = [[1], [0, 2], [1]]
    c2 = velocity_gain(np.array([1, 2, 1]), params)
    for _ in range(30 * params.substeps):
        history = [*history[1:], x.copy()]
        old = history[0]  # x(s − lag)
        a = np.array([
            -sum(params.c1 * (x[i, :2] - old[j, :2]) + c2[i] * (x[i, 2:4] - old[j, 2:4])
                 for j in neighbours[i]) - x[i, 2:4]
            for i in range(3)
        ])
        x[:, 4:] = a
        x[:, 2:4] += h * a
        x[:, :2] += h * x[:, 2:4]
    np.testing.assert_allclose(neg.centre.p_hat, x[:, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(neg.centre.v_hat, x[:, 2:4], rtol=0, atol=1e-12)


def test_negotiation_converges_under_packet_loss(rng):
    """Bound: with 20 % of messages lost, max_ij ‖p̂_i − p̂_j‖ < 1e-4 m and |v̂| < 1e-4 m/s after 30 s
    on a frozen connected graph, within 0.2 m of the initial mean (measured: 8e-8 m, as loss-free; same
    at 50 % loss)."""
    p = lattice(rng)
    neg = negotiate(p, CommsParams(loss=0.2), 30.0)
    assert consensus_error(neg.centre.p_hat) < 1e-4
    assert np.abs(neg.centre.v_hat).max() < 1e-4
    assert np.linalg.norm(neg.centre.p_hat - p.mean(0), axis=1).max() < 0.2


def test_delay_slows_the_negotiation_monotonically(rng):
    """Looser bound: with up to 0.5 s fixed delay the estimates still agree to 1 mm within 30 s; the time
    to get there grows with the delay (measured 15.5 / 16.2 / 19.9 s for 0 / 0.2 / 0.5 s)."""
    p = lattice(rng)
    times = [negotiate(p, CommsParams(delay=delay), 30.0, tol=1e-3) for delay in (0.0, 0.2, 0.5)]
    assert max(times) < 30.0
    assert times[0] < times[1] < times[2]
    assert times[2] > 1.2 * times[0]


def test_negotiation_converges_with_random_delay_and_one_message_per_step(rng):
    """Bandwidth 1 (one neighbour decoded per 1 ms sub-step) plus 0.1 s + Exp(0.1 s) delay and 20 % loss:
    still 1 mm agreement within 30 s (measured 15.3 s; 15.0 s ideal)."""
    p = lattice(rng, rings=3)
    comms = CommsParams(loss=0.2, delay=0.1, jitter=0.1, jitter_distribution="exponential", bandwidth=1)
    assert negotiate(p, comms, 30.0, tol=1e-3) < 30.0


def test_removing_robots_keeps_the_survivors_links(rng):
    """retain() on a delayed network equals isolating the failed robots: the survivors' message history
    and per-edge copies are carried over under their new indices."""
    p = lattice(rng, rings=3)
    keep = np.ones(len(p), dtype=bool)
    keep[[0, 5, 17, 30]] = False
    isolated = p.copy()
    isolated[~keep] = 1e4 * (1.0 + np.arange(4))[:, None]  # far from everyone: no edges
    comms = CommsParams(delay=0.004)
    full, cut = (LossyNegotiator(comms=comms, rng=np.random.default_rng(0)) for _ in range(2))
    for neg in (full, cut):
        neg.reset(p)
        for k in range(50):
            neg.step(metric_graph(p, 8.4), k * DT, DT)
    cut.retain(keep)
    for k in range(50, 100):
        full.step(metric_graph(isolated, 8.4), k * DT, DT)
        cut.step(metric_graph(p[keep], 8.4), k * DT, DT)
    np.testing.assert_allclose(cut.centre.p_hat, full.centre.p_hat[keep], rtol=0, atol=1e-12)
    np.testing.assert_allclose(cut.centre.a_hat, full.centre.a_hat[keep], rtol=0, atol=1e-10)


def test_bandwidth_keeps_a_uniform_random_subset_of_at_most_k_messages():
    n, k = 4, 3
    receiver = np.repeat(np.arange(n), [1, 5, 8, 0 + 2])
    delivered = np.ones(receiver.size, dtype=bool)
    delivered[[1, 2]] = False  # robot 1 gets 3 of its 5 messages
    rng = np.random.default_rng(0)
    picks = np.array([bandwidth_mask(receiver, delivered, k, n, rng) for _ in range(4000)])
    assert not picks[:, ~delivered].any()
    counts = np.stack([np.bincount(receiver[row], minlength=n) for row in picks])
    assert np.array_equal(np.unique(counts, axis=0), [[1, 3, 3, 2]])  # min(k, delivered) per receiver
    frequency = picks.mean(0)[receiver == 2]  # 3 of 8 delivered: each with probability 3/8
    np.testing.assert_allclose(frequency, 3 / 8, atol=0.03)


def test_shepherding_with_packet_loss_stays_one_swarm_in_closed_loop():
    """Case 3 (n = 100) with 20 % loss: one component throughout 30 s, estimates agree to 1 mm, within
    0.2 m of the initial centroid (the loss-free closed-loop bounds of test_paper_claims)."""
    traj = simulate(make_scenario("case3", seed=0), ShepherdingController(), duration=30.0, record_every=100,
                    faults=FaultConfig(comms=CommsParams(loss=0.2)), seed=1)
    assert np.all(traj.metrics["components"] == 1)
    assert consensus_error(traj.p_hat[-1]) < 1e-3
    assert traj.metrics["negotiation_pos_error"][-1] < 0.2
    assert traj.info["faults"]["loss"] == 0.2


# ------------------------------------------------------------------------------------------------
# failures
# ------------------------------------------------------------------------------------------------


def test_ten_percent_of_drones_failing_mid_flight_leave_one_swarm():
    """Case 3 (n = 100): 10 random robots removed at t = 20 s. The 90 survivors stay one component to
    60 s, re-negotiate to one centre (1 mm) and stay compact; the failed robots stay where they failed."""
    scenario = make_scenario("case3", seed=0)
    faults = FaultConfig(failure_fraction=0.1, failure_time=20.0)
    traj = simulate(scenario, ShepherdingController(), duration=60.0, record_every=100, faults=faults, seed=1)
    failed = ~traj.alive[-1]
    assert failed.sum() == 10
    after = traj.times >= 20.0 - 1e-9
    assert np.all(traj.alive[~after]) and np.all(traj.alive[after] == ~failed)
    assert np.all(traj.metrics["alive"][after] == 90)
    assert np.all(traj.metrics["components"] == 1)
    survivors = traj.p_hat[-1][~failed]
    assert consensus_error(survivors) < 1e-3
    assert np.abs(traj.v_hat[-1][~failed]).max() < 1e-3
    assert np.all(np.isnan(traj.p_hat[-1][failed]))
    np.testing.assert_array_equal(traj.positions[-1][failed], traj.positions[after][0][failed])
    assert traj.metrics["min_distance"][-1] > 1.0
    assert traj.metrics["m1"][-1] < 0.12  # the hole closes: uniform again


def test_tracking_survives_losing_half_of_the_informed_robots():
    """Track (n = 50, 10 informed): 5 informed robots fail at 10 s; the other 5 still lead, p̂ within 0.1 m
    of the reference at 20 s."""
    scenario = make_scenario("track", seed=0)
    lost = np.flatnonzero(scenario.informed)[:5]
    faults = FaultConfig(failures=FailureSchedule.at(10.0, lost))
    traj = simulate(scenario, ShepherdingController(), duration=20.0, record_every=100, faults=faults)
    assert traj.alive[-1].sum() == 45
    assert traj.metrics["negotiation_pos_error"][-1] < 0.1
    assert np.all(traj.metrics["components"] == 1)


def test_metrics_cover_the_alive_robots_only_for_a_stateless_baseline():
    scenario = make_scenario("case1", seed=0)
    faults = FaultConfig(failures=FailureSchedule((FailureEvent(1.0, (0, 3)), FailureEvent(2.5, (7,)))))
    traj = simulate(scenario, OlfatiController(), duration=4.0, record_every=50, faults=faults)
    alive = traj.alive[-1]
    assert alive.sum() == 7
    expect = metrics.snapshot(traj.positions[-1][alive], traj.velocities[-1][alive], scenario.r_s)
    for key in ("m1", "m2", "min_distance", "components"):
        assert traj.metrics[key][-1] == pytest.approx(expect[key])
    assert np.all(traj.velocities[-1][~alive] == 0.0)


def test_failure_schedule_is_plain_data():
    schedule = FailureSchedule((FailureEvent(5.0, (2, 4)), FailureEvent(1.0, (0,))))
    np.testing.assert_array_equal(schedule.failure_times(6), [1.0, np.inf, 5.0, np.inf, 5.0, np.inf])
    np.testing.assert_array_equal(schedule.failed(4.0, 6), [True, False, False, False, False, False])
    assert schedule.robots == (2, 4, 0)
    assert schedule.describe() == "2 robots at 5 s; 1 robots at 1 s"
    a = random_failures(100, 0.1, 20.0, np.random.default_rng(3))
    b = random_failures(100, 0.1, 20.0, np.random.default_rng(3))
    assert a == b and len(set(a.robots)) == 10 and a.events[0].time == 20.0
    with pytest.raises(ValueError, match="out of range"):
        schedule.failure_times(4)


def test_trajectory_with_failures_round_trips(tmp_path):
    faults = FaultConfig(failures=FailureSchedule.at(0.5, [1]), comms=CommsParams(loss=0.1))
    traj = simulate(make_scenario("case1", seed=0), ShepherdingController(), duration=1.0, faults=faults, seed=2)
    traj.save(tmp_path / "t.npz")
    back = Trajectory.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.alive, traj.alive)
    assert back.info["faults"] == json.loads(json.dumps(faults.describe()))
    assert back.info["faults"]["failures"] == "1 robots at 0.5 s"


def test_a_run_without_faults_is_unchanged():
    scenario = make_scenario("case1", seed=0)
    plain = simulate(scenario, ShepherdingController(), duration=2.0)
    empty = simulate(scenario, ShepherdingController(), duration=2.0, faults=FaultConfig())
    assert plain.alive is None and np.all(empty.alive)
    np.testing.assert_array_equal(plain.positions, empty.positions)
    np.testing.assert_array_equal(plain.p_hat, empty.p_hat)


# ------------------------------------------------------------------------------------------------
# sensing
# ------------------------------------------------------------------------------------------------


def test_exact_sensing_through_the_hook_gives_the_same_law(rng):
    p = lattice(rng)
    state = as_state(p, rng.normal(0.0, 1.0, p.shape))
    plain, sensed = ShepherdingController(), ShepherdingController(sensing=SensingModel(SensingParams(), rng))
    for c in (plain, sensed):
        c.reset(state)
    np.testing.assert_array_equal(sensed(state, DT), plain(state, DT))
    np.testing.assert_array_equal(sensed.herding, plain.herding)


def test_sensing_noise_has_the_configured_spread(rng):
    p = hex_lattice(8, 2.0)
    v = rng.normal(0.0, 1.0, p.shape)
    graph = metric_graph(p, 8.4)
    params = SensingParams(position_noise=0.2, velocity_noise=0.3, self_position_noise=0.4,
                           self_velocity_noise=0.5)
    model = SensingModel(params, np.random.default_rng(1))
    seen = model.perceive(as_state(p, v), graph)
    np.testing.assert_allclose(np.std(seen.graph.offset - graph.offset), 0.2, rtol=0.05)
    np.testing.assert_allclose(seen.graph.distance, np.linalg.norm(seen.graph.offset, axis=1))
    relative = model.relative_velocities(graph, v)
    np.testing.assert_allclose(np.std(relative - (v[graph.j] - v[graph.i])), 0.3, rtol=0.05)
    np.testing.assert_allclose(np.std(seen.positions - p), 0.4, rtol=0.15)
    np.testing.assert_allclose(np.std(seen.velocities - v), 0.5, rtol=0.15)
    error = seen.graph.offset - graph.offset
    assert abs(np.corrcoef(error[:, 0], error[:, 1])[0, 1]) < 0.05  # independent axes


def test_field_of_view_keeps_the_neighbours_ahead():
    np.testing.assert_array_equal(
        in_field_of_view(np.array([0.0, 1.5, -1.5, 1.6, np.pi]), 0.0, np.pi), [True, True, True, False, False]
    )
    behind = np.array([np.pi - 0.1, -np.pi + 0.1])
    np.testing.assert_array_equal(in_field_of_view(behind, np.pi, 0.5), [True, True])
    p = hex_lattice(6, 2.0, rotation=0.1)
    graph = metric_graph(p, 8.4)
    seen = SensingModel(SensingParams(field_of_view=np.pi), np.random.default_rng(0)).perceive(
        as_state(p, np.zeros_like(p)), graph, heading=0.0
    )
    assert np.all(seen.graph.offset[:, 0] >= -1e-9)  # heading +x, ± 90°
    assert 0.45 < seen.graph.i.size / graph.i.size < 0.55


def test_shepherding_tolerates_moderate_sensing_noise():
    """Case 1 (n = 10) with 0.1 m / 0.1 m/s noise on every measurement: one swarm, no collision, 30 s."""
    sensing = SensingParams(position_noise=0.1, velocity_noise=0.1, self_position_noise=0.1,
                            self_velocity_noise=0.1)
    traj = simulate(make_scenario("case1", seed=0), ShepherdingController(), duration=30.0, record_every=100,
                    faults=FaultConfig(sensing=sensing), seed=4)
    assert np.all(traj.metrics["components"] == 1)
    assert traj.metrics["min_distance"][-1] > 1.5


# ------------------------------------------------------------------------------------------------
# configuration
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: CommsParams(loss=1.0), "CommsParams.loss"),
        (lambda: CommsParams(loss=-0.1), "CommsParams.loss"),
        (lambda: CommsParams(delay=-0.01), "CommsParams.delay"),
        (lambda: CommsParams(jitter=float("nan")), "CommsParams.jitter"),
        (lambda: CommsParams(jitter_distribution="gauss"), "CommsParams.jitter_distribution"),
        (lambda: CommsParams(bandwidth=0), "CommsParams.bandwidth"),
        (lambda: CommsParams(bandwidth=2.5), "CommsParams.bandwidth"),
        (lambda: SensingParams(position_noise=-1.0), "SensingParams.position_noise"),
        (lambda: SensingParams(self_velocity_noise=float("inf")), "SensingParams.self_velocity_noise"),
        (lambda: SensingParams(field_of_view=0.0), "SensingParams.field_of_view"),
        (lambda: SensingParams(field_of_view=7.0), "SensingParams.field_of_view"),
        (lambda: FaultConfig(failure_fraction=1.0), "FaultConfig.failure_fraction"),
        (lambda: FaultConfig(failure_time=-1.0), "FaultConfig.failure_time"),
        (lambda: simulate(make_scenario("case1", seed=0), "shepherding", duration=0.1, seed=-1), "simulate\\(seed\\)"),
        (lambda: FaultConfig(failures=FailureSchedule(), failure_fraction=0.1), "FaultConfig.failures"),
        (lambda: FaultConfig(comms=0.2), "FaultConfig.comms"),
        (lambda: FailureEvent(-1.0, (0,)), "FailureEvent.time"),
        (lambda: FailureEvent(1.0, (-2,)), "FailureEvent.robots"),
        (lambda: FailureSchedule((FailureEvent(1, (3,)), FailureEvent(2, (3,)))), "FailureSchedule.events"),
        (lambda: random_failures(10, 1.5, 0.0, np.random.default_rng(0)), "random_failures.fraction"),
        (lambda: ShepherdingController(None, NegotiationParams(), negotiator=Negotiator()), "ShepherdingController"),
    ],
)
def test_bad_configuration_names_the_field(make, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()


def test_faults_that_a_controller_cannot_take_are_refused():
    scenario = make_scenario("case1", seed=0)
    with pytest.raises(ValueError, match=r"FaultConfig\.comms"):
        simulate(scenario, OlfatiController(), duration=0.1, faults=FaultConfig(comms=CommsParams(loss=0.1)))
    with pytest.raises(ValueError, match="fewer than 2"):
        nine = FaultConfig(failures=FailureSchedule.at(0.0, range(9)))
        simulate(scenario, OlfatiController(), duration=0.1, faults=nine)
    neg = LossyNegotiator(rng=np.random.default_rng(0))
    p = scenario.positions
    neg.reset(p)
    neg.step(metric_graph(p, 8.4), 0.0, DT)
    with pytest.raises(ValueError, match="sub-step changed"):
        neg.step(metric_graph(p, 8.4), DT, 2 * DT)
    with pytest.raises(ValueError, match="Generator"):
        LossyNegotiator()
