"""Scenario generators, references and the registry (SPEC §8)."""

import math
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import layout_numpy

from herdsim.controllers.base import PAPER, ReferenceSample
from herdsim.envs.benchmark import metrics, scenarios
from herdsim.envs.benchmark.scenarios import (
    SCENARIOS,
    Scenario,
    StraightLine,
    StraightThenCircle,
    ToTarget,
    annulus,
    attachment_cloud,
    from_positions,
    informed_mask,
    make_scenario,
    scenario_parameters,
)

EXPECTED = {  # name: (n, informed, duration)
    "case1": (10, 0, 100.0),
    "case2": (50, 0, 100.0),
    "case3": (100, 0, 100.0),
    "case4": (100, 0, 100.0),
    "track": (50, 10, 120.0),
}


def test_registry_names():
    assert set(SCENARIOS) == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_registered_scenarios_start_connected_and_at_rest(name, seed):
    s = make_scenario(name, seed=seed)
    n, n_informed, duration = EXPECTED[name]
    assert s.name == name
    assert s.positions.shape == (n, 2)
    assert s.n == n and s.dim == 2
    assert metrics.n_components(s.positions, PAPER.r_s) == 1
    assert np.all(s.velocities == 0.0)
    assert s.n_informed == n_informed
    assert s.duration == duration
    assert s.r_s == PAPER.r_s
    assert s.reconstructed
    assert (s.reference is None) == (n_informed == 0)
    assert s.description


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_same_seed_same_layout_and_different_seeds_differ(name):
    a, b, c = make_scenario(name, seed=7), make_scenario(name, seed=7), make_scenario(name, seed=8)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.informed, b.informed)
    assert not np.allclose(a.positions, c.positions)


def test_overrides_and_parameters():
    s = make_scenario("case3", seed=0, n=200, duration=150.0)
    assert s.n == 200 and s.duration == 150.0
    assert make_scenario("track", seed=0, n_informed=3).n_informed == 3
    assert scenario_parameters("case4") == {
        "n": 100, "r_inner": 18.0, "r_outer": 28.0, "min_spacing": 2.5, "duration": 100.0, "r_s": PAPER.r_s,
    }
    rng = np.random.default_rng(0)
    assert SCENARIOS["case2"](rng, n=20).n == 20  # the factories take the generator directly


def test_unknown_name_and_override_raise_clear_errors():
    names = "'case1', 'case2', 'case3', 'case4', 'track'"
    with pytest.raises(ValueError, match=f"unknown scenario 'case9'.*{names}"):
        make_scenario("case9")
    with pytest.raises(ValueError, match=r"no parameter \['spacingg'\].*valid overrides"):
        make_scenario("case1", spacingg=3.0)


def test_scenario_arrays_are_read_only_copies():
    p = attachment_cloud(10, 6.0, np.random.default_rng(0))
    s = from_positions(p)
    p[0] = 1e3  # the caller's array is not shared
    assert s.positions[0, 0] != 1e3
    with pytest.raises(ValueError, match="read-only"):
        s.positions[0, 0] = 0.0
    state = s.initial_state()
    state.positions[0, 0] = 5.0  # a writable copy for integrators
    assert s.positions[0, 0] != 5.0


@pytest.mark.parametrize(
    ("n", "spacing", "seeds", "band"),
    [
        (10, 6.0, 60, (3.2, 3.7)),  # measured 3.44 over 20000 seeds (SPEC §8: ≈ 3.7)
        (50, 8.4, 30, (3.9, 4.4)),  # measured 4.13 (SPEC §8: 3.8–4.0)
        (100, 6.0, 20, (2.65, 3.0)),  # measured 2.81 (SPEC §8: ≈ 2.9)
    ],
)
def test_attachment_cloud_spacing_statistics(n, spacing, seeds, band):
    nn_means = []
    for seed in range(seeds):
        p = attachment_cloud(n, spacing, np.random.default_rng(seed))
        nn = metrics.nearest_neighbour_distances(p)
        assert nn.min() >= 0.35 * spacing - 1e-9  # rejection distance
        assert metrics.n_components(p, PAPER.r_s) == 1
        np.testing.assert_allclose(p.mean(axis=0), 0.0, atol=1e-9)
        nn_means.append(nn.mean())
    assert band[0] < np.mean(nn_means) < band[1]


def test_attachment_cloud_case2_radius_band():
    m2 = [metrics.swarm_radius_m2(attachment_cloud(50, 8.4, np.random.default_rng(s))) for s in range(30)]
    assert 24.0 < np.mean(m2) < 34.0  # measured 29.5; SPEC §8: M2 ≈ 28–39 m
    assert min(m2) > 15.0


def test_attachment_cloud_is_connected_at_the_spacing_limit_and_in_3d():
    p = attachment_cloud(300, PAPER.r_s, np.random.default_rng(3))
    assert metrics.n_components(p, PAPER.r_s) == 1
    q = attachment_cloud(200, 6.0, np.random.default_rng(3), d=3)
    assert q.shape == (200, 3)
    assert metrics.n_components(q, PAPER.r_s) == 1
    assert metrics.min_pairwise_distance(q) >= 0.35 * 6.0 - 1e-9


def test_attachment_cloud_large_n():
    p = attachment_cloud(2000, 6.0, np.random.default_rng(0))
    assert p.shape == (2000, 2)
    assert metrics.min_pairwise_distance(p) >= 0.35 * 6.0 - 1e-9
    assert metrics.n_components(p, PAPER.r_s) == 1
    assert 2.3 < metrics.nearest_neighbour_distances(p).mean() < 2.7  # denser as it grows (2.5 at n = 1000)


def test_attachment_cloud_rejects_bad_arguments():
    with pytest.raises(ValueError, match="exceeds r_s"):
        attachment_cloud(10, 9.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="min_separation_factor"):
        attachment_cloud(10, 6.0, np.random.default_rng(0), min_separation_factor=1.0)
    with pytest.raises(ValueError, match=r"attachment_cloud\.d"):
        attachment_cloud(10, 6.0, np.random.default_rng(0), d=4)


@pytest.mark.parametrize("seed", range(3))
def test_annulus_layout(seed):
    p = annulus(100, 18.0, 28.0, 2.5, np.random.default_rng(seed))
    r = np.linalg.norm(p, axis=1)
    assert p.shape == (100, 2)
    assert r.min() >= 18.0 and r.max() <= 28.0
    assert metrics.min_pairwise_distance(p) >= 2.5
    assert metrics.n_components(p, PAPER.r_s) == 1
    assert metrics.largest_void(p) > 5.0  # the hole of radius 18 m, ≈ 6 mean spacings


def test_annulus_impossible_requests_raise():
    with pytest.raises(ValueError, match="do not fit"):
        annulus(300, 18.0, 28.0, 2.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="no connected layout"):
        annulus(4, 30.0, 31.0, 0.5, np.random.default_rng(0), attempts=3)  # 4 robots cannot span a 30 m ring


def test_straight_then_circle_junction_speed_and_acceleration():
    start = np.array([3.0, -2.0])
    ref = StraightThenCircle(start)
    assert ref.omega == pytest.approx(0.05)
    eps = 1e-6
    before, after = ref(30.0 - eps), ref(30.0 + eps)
    np.testing.assert_allclose(before.position, start + np.array([60.0, 0.0]), atol=1e-5)
    np.testing.assert_allclose(after.position, before.position, atol=1e-5)
    np.testing.assert_allclose(after.velocity, before.velocity, atol=1e-6)
    np.testing.assert_allclose(before.acceleration, 0.0)
    t = np.linspace(0.0, 200.0, 4001)
    s = ref(t)
    assert s.position.shape == s.velocity.shape == s.acceleration.shape == (4001, 2)
    np.testing.assert_allclose(np.linalg.norm(s.velocity, axis=1), 2.0)
    circle = t > 30.0
    np.testing.assert_allclose(np.linalg.norm(s.position[circle] - ref.circle_centre, axis=1), 40.0)
    np.testing.assert_allclose(np.linalg.norm(s.acceleration[circle], axis=1), 2.0**2 / 40.0)
    toward_centre = ref.circle_centre - s.position[circle]
    np.testing.assert_allclose(np.einsum("td,td->t", s.acceleration[circle], toward_centre), 0.1 * 40.0)
    # velocity and acceleration are the derivatives of position and velocity
    h = 1e-4
    for tk in (5.0, 31.0, 77.7, 150.0):
        np.testing.assert_allclose((ref(tk + h).position - ref(tk - h).position) / (2 * h), ref(tk).velocity,
                                   atol=1e-6)
        np.testing.assert_allclose((ref(tk + h).velocity - ref(tk - h).velocity) / (2 * h),
                                   ref(tk).acceleration, atol=1e-6)
    # a full turn (2π R / v = 125.7 s after the junction) returns to the junction
    junction = start + np.array([60.0, 0.0])
    np.testing.assert_allclose(ref(30.0 + 2 * math.pi * 40.0 / 2.0).position, junction, atol=1e-9)


def test_reference_scalar_matches_vectorised_and_3d_keeps_altitude():
    ref = StraightThenCircle(np.array([0.0, 0.0, 20.0]), speed=1.5, straight_time=10.0, radius=25.0)
    t = np.array([0.0, 9.9, 10.0, 42.0])
    batch = ref(t)
    for k, tk in enumerate(t):
        single = ref(float(tk))
        assert isinstance(single, ReferenceSample)
        assert single.position.shape == (3,)
        np.testing.assert_allclose(batch.position[k], single.position)
        np.testing.assert_allclose(batch.velocity[k], single.velocity)
    np.testing.assert_allclose(batch.position[:, 2], 20.0)
    np.testing.assert_allclose(batch.velocity[:, 2], 0.0)


def test_straight_line_and_to_target():
    line = StraightLine(np.array([1.0, 2.0]), np.array([0.5, -0.5]))
    np.testing.assert_allclose(line(4.0).position, [3.0, 0.0])
    np.testing.assert_allclose(line(4.0).velocity, [0.5, -0.5])
    go = ToTarget(np.array([0.0, 0.0]), np.array([30.0, 40.0]), speed=2.0)
    assert go.arrival_time == pytest.approx(25.0)
    mid, end = go(10.0), go(100.0)
    np.testing.assert_allclose(mid.position, [12.0, 16.0])
    np.testing.assert_allclose(mid.velocity, [1.2, 1.6])
    assert np.linalg.norm(mid.velocity) == pytest.approx(2.0)
    np.testing.assert_allclose(end.position, [30.0, 40.0])
    np.testing.assert_allclose(end.velocity, 0.0)
    np.testing.assert_allclose(go(-1.0).position, 0.0)
    np.testing.assert_allclose(go(-1.0).velocity, 0.0)


def test_reference_validation():
    with pytest.raises(ValueError, match=r"StraightThenCircle\.radius"):
        StraightThenCircle(np.zeros(2), radius=0.0)
    with pytest.raises(ValueError, match=r"StraightThenCircle\.start"):
        StraightThenCircle(np.zeros(4))
    with pytest.raises(ValueError, match=r"ToTarget\.speed"):
        ToTarget(np.zeros(2), np.ones(2), speed=-1.0)


def test_track_reference_starts_at_the_initial_centroid():
    s = make_scenario("track", seed=4)
    np.testing.assert_allclose(s.reference(0.0).position, s.positions.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(s.reference(50.0).velocity), 2.0)


def test_from_positions_accepts_any_connected_layout_and_reference():
    p = np.column_stack([np.arange(12) * 5.0, np.zeros(12), np.full(12, 20.0)])  # a 3-D line at 20 m
    ref = ToTarget(p.mean(axis=0), p.mean(axis=0) + np.array([50.0, 0.0, 0.0]))
    s = from_positions(p, reference=ref, duration=60.0)
    assert s.dim == 3 and not s.reconstructed and s.name == "custom"
    assert s.n_informed == round(12 / 5)  # default: 1/5 informed
    np.testing.assert_array_equal(from_positions(p, reference=ref).informed, s.informed)  # deterministic
    assert from_positions(p, reference=ref, informed=np.arange(12) < 12).n_informed == 12
    assert from_positions(p, reference=ref, informed=np.array([0, 5])).n_informed == 2
    rng = np.random.default_rng(1)
    assert from_positions(p, reference=ref, informed=7, rng=rng).n_informed == 7


def test_disconnected_user_positions_raise_unless_allowed():
    p = np.vstack([np.zeros((1, 2)), [[5.0, 0.0]], [[50.0, 0.0]], [[53.0, 0.0]]])
    with pytest.raises(ValueError, match=r"not connected under r_s = 8.4 m \(2 components"):
        from_positions(p)
    assert from_positions(p, require_connected=False).n == 4


def test_invalid_scenarios_raise_clear_errors():
    p = attachment_cloud(10, 6.0, np.random.default_rng(0))
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"NaN/inf \(robots \[3\]\)"):
        from_positions(bad)
    ref = StraightLine(np.zeros(2), np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match=r"informed count must be an int in \[0, n = 10\]"):
        from_positions(p, reference=ref, informed=11)
    with pytest.raises(ValueError, match="11 indices for 10 robots"):
        from_positions(p, reference=ref, informed=np.arange(11))
    with pytest.raises(ValueError, match="distinct"):
        from_positions(p, reference=ref, informed=np.array([1, 1]))
    with pytest.raises(ValueError, match="informed but there is no reference"):
        from_positions(p, informed=2)
    with pytest.raises(ValueError, match="no robot is informed"):
        from_positions(p, reference=ref, informed=0)
    with pytest.raises(ValueError, match="the reference returns shape"):
        from_positions(p, reference=StraightLine(np.zeros(3), np.ones(3)))
    with pytest.raises(ValueError, match="at least 2 robots"):
        from_positions(p[:1])
    with pytest.raises(ValueError, match=r"\(n, 2\) or \(n, 3\)"):
        from_positions(np.zeros((5, 4)))
    with pytest.raises(ValueError, match="velocities must be"):
        from_positions(p, velocities=np.zeros((10, 3)))
    with pytest.raises(ValueError, match="duration"):
        Scenario("x", p, duration=0.0)
    with pytest.raises(ValueError, match="mask"):
        informed_mask(np.ones(9, bool), 10, has_reference=True)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 400), spacing=st.floats(0.5, PAPER.r_s), factor=st.floats(0.0, 0.9), d=st.sampled_from([2, 3]),
       seed=st.integers(0, 2**32 - 1))
def test_attachment_cloud_equals_the_numpy_fill(n, spacing, factor, d, seed):
    """The compiled fill draws the same proposals and accepts the same ones as the k-d tree formulation it
    replaced: the same cloud, bit for bit, and the generator left in the same state."""
    ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
    cloud = attachment_cloud(n, spacing, ours, d, factor)
    with mock.patch.object(scenarios, "sequential_fill_batch", layout_numpy.sequential_fill_batch):
        expected = attachment_cloud(n, spacing, theirs, d, factor)
    np.testing.assert_array_equal(cloud, expected)
    assert ours.random() == theirs.random()


@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 120), inner=st.floats(0.0, 20.0), width=st.floats(5.0, 30.0), seed=st.integers(0, 2**32 - 1))
def test_annulus_equals_the_numpy_fill(n, inner, width, seed):
    """The ring (no attachment: absolute proposals) is the numpy formulation's too, layouts and refusals alike."""
    def ring(fill):
        rng = np.random.default_rng(seed)
        with mock.patch.object(scenarios, "sequential_fill_batch", fill):
            try:
                return annulus(n, inner, inner + width, 2.0, rng, r_s=18.0)
            except ValueError as err:
                return str(err)

    ours, theirs = ring(scenarios.sequential_fill_batch), ring(layout_numpy.sequential_fill_batch)
    if isinstance(ours, str):
        assert ours == theirs
    else:
        np.testing.assert_array_equal(ours, theirs)
