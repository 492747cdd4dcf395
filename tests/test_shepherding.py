"""The shepherding law's formulas (SPEC §4) and its controller's invariants."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.law_numpy import gaussian_rho
from scipy.optimize import brentq

from herdsim.controllers.base import SwarmState
from herdsim.controllers.graph import line_of_sight, metric_graph
from herdsim.controllers.negotiation import VirtualCentre
from herdsim.controllers.shepherding import (
    ShepherdingController,
    ShepherdingParams,
    alignment_weight,
    pair_force,
    shepherding_acceleration,
)


def zero_of_pair_force(params, low, high):
    return brentq(lambda r: pair_force(r, params), low, high, xtol=1e-9)


def test_pair_force_zero_recommended_reading():
    assert zero_of_pair_force(ShepherdingParams(epsilon=0.0), 2.0, 4.0) == pytest.approx(151 / 51, abs=1e-3)
    assert zero_of_pair_force(ShepherdingParams(epsilon=0.0), 2.0, 4.0) == pytest.approx(2.961, abs=1e-3)
    assert zero_of_pair_force(ShepherdingParams(), 2.0, 4.0) == pytest.approx(2.944, abs=1e-3)


def test_pair_force_zero_as_printed():
    params = ShepherdingParams(epsilon=0.0, repulsion="as_printed")
    assert zero_of_pair_force(params, 0.2, 0.9) == pytest.approx(0.464, abs=1e-3)


def test_pair_force_table_of_spec():
    r = np.array([1.5, 2.0, 2.5, 3.0, 4.0, 6.0, 8.4])
    expect = [-5.37, -1.97, -0.56, 0.04, 0.32, 0.11, 0.008]
    np.testing.assert_allclose(pair_force(r, ShepherdingParams()), expect, atol=0.006)


def test_rho_is_a_normal_pdf():
    z = np.linspace(-30, 40, 20001)
    assert np.trapezoid(gaussian_rho(z, 1.5, 8.4), z) == pytest.approx(1.0, abs=1e-6)
    assert z[np.argmax(gaussian_rho(z, 1.5, 8.4))] == pytest.approx(1.5, abs=0.01)


def test_alignment_weight_endpoints():
    params = ShepherdingParams()
    np.testing.assert_allclose(alignment_weight(np.array([0.0, 3.0, 5.7, 8.4, 9.0]), params), [1, 1, 0.5, 0, 0])
    printed = ShepherdingParams(alignment="as_printed")
    np.testing.assert_allclose(alignment_weight(np.array([3.0 + 1e-9, 8.4 - 1e-9]), printed), [0, 1], atol=1e-6)


def test_two_robots_at_equilibrium_feel_no_force():
    r_star = zero_of_pair_force(ShepherdingParams(), 2.0, 4.0)
    p = np.array([[0.0, 0.0], [r_star, 0.0]])
    g = metric_graph(p, 8.4)
    los, herding = line_of_sight(g)
    centre = VirtualCentre(p.copy(), np.zeros_like(p), np.zeros_like(p))  # centre at each robot: no pull
    u = shepherding_acceleration(p, np.zeros_like(p), los, herding, centre, ShepherdingParams())
    np.testing.assert_allclose(u, 0.0, atol=1e-9)


def test_boundary_robot_is_pulled_to_the_centre_and_interior_is_not():
    p = np.array([[0.0, 0.0], [20.0, 0.0]])  # no neighbours: both herding
    los, herding = line_of_sight(metric_graph(p, 8.4))
    centre = VirtualCentre(np.tile([10.0, 0.0], (2, 1)), np.zeros_like(p), np.zeros_like(p))
    u = shepherding_acceleration(p, np.zeros_like(p), los, herding, centre, ShepherdingParams())
    np.testing.assert_allclose(u, [[0.45 * 10, 0.0], [-0.45 * 10, 0.0]])


def test_saturation_bounds_the_acceleration(rng):
    params = ShepherdingParams(max_acceleration=2.0)
    p = rng.uniform(0, 10, (30, 2))
    c = ShepherdingController(params)
    c.reset(SwarmState(p, np.zeros_like(p)))
    u = c(SwarmState(p, np.zeros_like(p)), 0.01)
    assert np.linalg.norm(u, axis=1).max() <= 2.0 + 1e-12


def test_initialisation_phase_removes_the_start_up_spike(rng):
    """SPEC §4.4: feeding forward â at t = 0 gives tens of m/s²; negotiating first removes it."""
    p = rng.uniform(0, 25, (60, 2))
    state = SwarmState(p, np.zeros_like(p))
    raw = ShepherdingController()
    raw.reset(state)
    peak_raw = np.linalg.norm(raw(state, 0.01), axis=1).max()
    from herdsim.controllers.negotiation import NegotiationParams

    warm = ShepherdingController(negotiation=NegotiationParams(init_time=30.0))
    warm.reset(state)
    warm.initialise(state, 0.01)
    peak_warm = np.linalg.norm(warm(state, 0.01), axis=1).max()
    assert peak_raw > 30.0
    assert peak_warm < 0.5 * peak_raw


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"r_s": 3.0}, "r_s"), ({"n_sectors": 2}, "n_sectors"), ({"r_b": -1.0}, "r_b"),
     ({"repulsion": "squared"}, "repulsion"), ({"epsilon": float("nan")}, "epsilon"),
     ({"max_acceleration": 0.0}, "max_acceleration")],
)
def test_invalid_parameters_name_field_value_and_range(kwargs, field):
    with pytest.raises(ValueError, match=f"ShepherdingParams.{field}") as err:
        ShepherdingParams(**kwargs)
    assert str(next(iter(kwargs.values()))) in str(err.value)


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 40), st.integers(0, 2**31 - 1))
def test_controller_is_permutation_equivariant(n, seed):
    r = np.random.default_rng(seed)
    p, v = r.uniform(0, 20, (n, 2)), r.normal(size=(n, 2))
    perm = r.permutation(n)
    a, b = ShepherdingController(), ShepherdingController()
    a.reset(SwarmState(p, v))
    b.reset(SwarmState(p[perm], v[perm]))
    for _ in range(3):
        ua, ub = a(SwarmState(p, v), 0.01), b(SwarmState(p[perm], v[perm]), 0.01)
        np.testing.assert_allclose(ub, ua[perm], atol=1e-9)
        assert np.all(np.isfinite(ua))


def test_role_hold_switches_only_after_the_role_persists():
    """SPEC A21 option: a flip-flopping test leaves the role alone; a lasting one switches after the hold."""
    from herdsim.controllers.shepherding import hold_roles

    roles, pending = np.array([False, False]), np.zeros(2)
    history = []
    for k in range(30):
        tested = np.array([k % 2 == 0, k >= 5])  # robot 0 flips every step, robot 1 changes for good at k = 5
        roles, pending = hold_roles(roles, pending, tested, 0.02, 0.2)
        history.append(roles.copy())
    history = np.array(history)
    assert not history[:, 0].any()  # never 0.2 s in a row: keeps its role
    assert not history[:14, 1].any() and history[14:, 1].all()  # switched after 10 steps = 0.2 s of the new role
    same, _ = hold_roles(roles, pending, np.array([True, False]), 0.02, 0.0)
    np.testing.assert_array_equal(same, [True, False])  # no hold: the test's roles at once


def test_role_hold_starts_from_the_tested_roles():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 12, (30, 2))
    v = rng.normal(0, 0.2, (30, 2))
    faithful = ShepherdingController()
    held = ShepherdingController(ShepherdingParams(role_hold=0.2))
    state = SwarmState(p, v, 0.0)
    for c in (faithful, held):
        c.reset(state)
    np.testing.assert_array_equal(faithful(state, 0.02), held(state, 0.02))  # same start, same roles
    with pytest.raises(ValueError, match="role_hold"):
        ShepherdingParams(role_hold=-1.0)
