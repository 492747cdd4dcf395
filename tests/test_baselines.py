"""Baselines: Olfati-Saber flocking (SPEC §6.1) and the reconstructed law of [11] (SPEC §6.2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.law_numpy import adjacency, phi, phi_alpha, rho_h, sigma1, sigma_grad, sigma_norm
from scipy.optimize import brentq

from herdsim.controllers.base import ReferenceSample, SwarmState
from herdsim.controllers.earlier_law import EarlierLawController, EarlierLawParams
from herdsim.controllers.graph import connected_components, line_of_sight, metric_graph
from herdsim.controllers.negotiation import VirtualCentre
from herdsim.controllers.olfati import OlfatiController, OlfatiParams
from herdsim.controllers.shepherding import ShepherdingParams, pair_force, shepherding_acceleration

DT = 0.01


def pair_state(distance: float, d: int = 2) -> SwarmState:
    """Two robots at rest on the x axis, ``distance`` m apart."""
    p = np.zeros((2, d))
    p[1, 0] = distance
    return SwarmState(p, np.zeros((2, d)))


def sparse_start(n: int, rng: np.random.Generator, r: float = 8.4) -> np.ndarray:
    """Case-2-like sparse cloud: each robot U(0.5, 1)·r from a random earlier one, ≥ 0.35 r from all."""
    points = [np.zeros(2)]
    while len(points) < n:
        angle = rng.uniform(0.0, 2.0 * np.pi)
        candidate = points[rng.integers(len(points))] + rng.uniform(0.5, 1.0) * r * np.array(
            [np.cos(angle), np.sin(angle)]
        )
        if np.min(np.linalg.norm(np.asarray(points) - candidate, axis=1)) >= 0.35 * r:
            points.append(candidate)
    return np.asarray(points)


def simulate(controller, positions: np.ndarray, duration: float, reference=None) -> tuple[np.ndarray, ...]:
    """Semi-implicit Euler point masses from rest; returns final (positions, velocities)."""
    p = positions.astype(float).copy()
    v = np.zeros_like(p)
    controller.reset(SwarmState(p, v, 0.0), reference=reference)
    for k in range(round(duration / DT)):
        v = v + DT * controller(SwarmState(p, v, k * DT), DT)
        p = p + DT * v
    return p, v


# ---------------------------------------------------------------- Olfati-Saber: the pure functions (the numpy
# oracle the kernel is checked against, tests/test_law_kernels.py)


def test_rho_h_values():
    np.testing.assert_allclose(rho_h(np.array([0.0, 0.1, 0.2, 0.6, 1.0, 1.2, -0.1]), 0.2),
                               [1.0, 1.0, 1.0, 0.5, 0.0, 0.0, 0.0], atol=1e-15)


def test_phi_zero_at_origin_for_uneven_gains():
    assert phi(np.array(0.0), 5.0, 5.0) == pytest.approx(0.0, abs=1e-15)
    assert phi(np.array(0.0), 2.0, 5.0) == pytest.approx(0.0, abs=1e-12)
    # φ ∈ (−b, a): repulsion saturates at −b, attraction at a.
    np.testing.assert_allclose(phi(np.array([-1e6, 1e6]), 2.0, 5.0), [-5.0, 2.0], atol=1e-5)


def test_sigma1_and_sigma_norm_values():
    assert sigma1(np.array(1.0)) == pytest.approx(1 / np.sqrt(2))
    assert float(sigma_norm(np.zeros(2), 0.1)) == 0.0
    assert float(sigma_norm(np.array([3.0, 4.0]), 0.1)) == pytest.approx((np.sqrt(1 + 0.1 * 25) - 1) / 0.1)


def test_derived_sigma_distances():
    params = OlfatiParams()
    assert round(params.d_alpha, 2) == 14.29
    assert round(params.r_alpha, 2) == 18.38


def test_sigma_grad_matches_finite_differences():
    rng = np.random.default_rng(1)
    z = rng.normal(scale=5.0, size=(20, 3))
    h = 1e-6
    columns = [(sigma_norm(z + h * e, 0.1) - sigma_norm(z - h * e, 0.1)) / (2 * h) for e in np.eye(3)]
    numeric = np.stack(columns, axis=1)
    np.testing.assert_allclose(sigma_grad(z, 0.1), numeric, rtol=1e-7, atol=1e-9)


def test_phi_alpha_equilibrium_and_signs():
    params = OlfatiParams()
    args = (params.r_alpha, params.d_alpha, params.h, params.a, params.b)
    assert float(phi_alpha(params.d_alpha, *args)) == pytest.approx(0.0, abs=1e-12)
    s_below = sigma_norm(np.array([[3.0], [6.5]]), params.epsilon)
    s_above = sigma_norm(np.array([[7.5], [8.3]]), params.epsilon)
    assert np.all(phi_alpha(s_below, *args) < 0)  # repulsive below d
    assert np.all(phi_alpha(s_above, *args) > 0)  # attractive between d and r
    assert float(phi_alpha(params.r_alpha, *args)) == pytest.approx(0.0, abs=1e-12)  # vanishes at r
    assert float(adjacency(params.r_alpha, params.r_alpha, params.h)) == pytest.approx(0.0, abs=1e-12)


def test_olfati_params_validation():
    with pytest.raises(ValueError, match=r"OlfatiParams\.b"):
        OlfatiParams(a=5.0, b=4.0)
    with pytest.raises(ValueError, match=r"OlfatiParams\.r"):
        OlfatiParams(d=7.0, r=7.0)
    with pytest.raises(ValueError, match=r"OlfatiParams\.h"):
        OlfatiParams(h=1.0)
    with pytest.raises(ValueError, match=r"OlfatiParams\.algorithm"):
        OlfatiParams(algorithm=3)


# ---------------------------------------------------------------- Olfati-Saber: the controller


def test_olfati_pair_at_lattice_distance_is_at_rest():
    controller = OlfatiController()
    state = pair_state(7.0)
    controller.reset(state)
    np.testing.assert_allclose(controller(state, DT), 0.0, atol=1e-12)


@pytest.mark.parametrize(("distance", "sign"), [(5.0, -1.0), (8.0, 1.0)])
def test_olfati_pair_repels_below_and_attracts_above_d(distance, sign):
    controller = OlfatiController()
    state = pair_state(distance)
    u = controller(state, DT)
    assert sign * u[0, 0] > 0.01 and sign * u[1, 0] < -0.01  # robot 0 towards/away from robot 1 on +x
    np.testing.assert_allclose(u.sum(axis=0), 0.0, atol=1e-12)  # reciprocal pair forces


def test_olfati_pair_value_matches_formula():
    params = OlfatiParams()
    state = pair_state(5.0)
    z = np.array([5.0, 0.0])
    s = sigma_norm(z, params.epsilon)
    expected = phi_alpha(s, params.r_alpha, params.d_alpha, params.h, params.a, params.b) * sigma_grad(z, 0.1)
    np.testing.assert_allclose(OlfatiController(params)(state, DT)[0], expected, rtol=1e-12)


def test_olfati_consensus_term_damps_relative_velocity():
    state = SwarmState(np.array([[0.0, 0.0], [7.0, 0.0]]), np.array([[0.0, 1.0], [0.0, -1.0]]))
    u = OlfatiController()(state, DT)
    a_ij = float(adjacency(OlfatiParams().d_alpha, OlfatiParams().r_alpha, 0.2))
    np.testing.assert_allclose(u, [[0.0, -2.0 * a_ij], [0.0, 2.0 * a_ij]], atol=1e-12)


def test_olfati_algorithm2_pulls_towards_static_gamma_agent():
    params = OlfatiParams(algorithm=2, c1_gamma=1.0, c2_gamma=2.0)
    controller = OlfatiController(params)
    start = SwarmState(np.array([[0.0, 0.0], [7.0, 0.0]]), np.zeros((2, 2)))
    controller.reset(start)  # γ-agent static at the centroid (3.5, 0)
    moved = SwarmState(start.positions + np.array([0.0, 4.0]), np.array([[0.5, 0.0], [0.5, 0.0]]))
    u = controller(moved, DT)
    # −c1 (q_i − q_r) − c2 p_i; the α-term vanishes (lattice distance, equal velocities).
    np.testing.assert_allclose(u, [[3.5 - 1.0, -4.0], [-3.5 - 1.0, -4.0]], atol=1e-12)
    assert OlfatiController(OlfatiParams())(moved, DT)[:, 1] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_olfati_algorithm2_tracks_a_moving_reference():
    def reference(t: float) -> ReferenceSample:
        return ReferenceSample(np.array([20.0 + 1.0 * t, 0.0]), np.array([1.0, 0.0]), np.zeros(2))

    positions = np.array([[0.0, 0.0], [7.0, 0.0], [3.5, 6.06]])
    p, v = simulate(OlfatiController(OlfatiParams(algorithm=2)), positions, 30.0, reference)
    np.testing.assert_allclose(v.mean(axis=0), [1.0, 0.0], atol=1e-3)  # flock moves with the γ-agent
    # At steady state c1 (centroid − q_r) = −c2 (v − p_r) = 0 for the mean (internal forces cancel).
    np.testing.assert_allclose(p.mean(axis=0), reference(30.0).position, atol=1e-2)


def test_olfati_algorithm1_fragments_from_sparse_start():
    """SPEC §6.1 / A14: Algorithm 1 'generically leads to regular fragmentation' (paper: Case 2, n = 50)."""
    positions = sparse_start(50, np.random.default_rng(7))
    assert connected_components(metric_graph(positions, 8.4))[0] == 1
    controller = OlfatiController()
    p, _ = simulate(controller, positions, 60.0)
    components, _ = connected_components(metric_graph(p, 8.4))
    assert components > 5
    assert controller.herding is None
    assert controller.graph.n == 50


# ---------------------------------------------------------------- [11]-reconstructed


def test_earlier_law_pair_equilibrium_near_beta_over_alpha():
    law = EarlierLawParams().to_shepherding()
    root = brentq(lambda r: float(pair_force(np.array(r), law)), 2.0, 4.0)
    assert root == pytest.approx(2.944, abs=1e-3)  # κ2/κ1 = 2.961 at ε = 0; 2.944 at ε = 0.1
    controller = EarlierLawController()
    np.testing.assert_allclose(controller(pair_state(root), DT), 0.0, atol=1e-10)
    u = controller(pair_state(2.96), DT)
    assert np.max(np.abs(u)) < 0.02 and u[0, 0] > 0  # barely attractive just beyond the zero
    assert controller(pair_state(2.5), DT)[0, 0] < -0.3  # repulsive inside


def test_earlier_law_equals_shepherding_law_without_herding():
    rng = np.random.default_rng(3)
    positions = rng.uniform(0.0, 15.0, size=(25, 2))
    velocities = rng.normal(size=(25, 2))
    state = SwarmState(positions, velocities)
    shep = ShepherdingParams(kappa3=0.0, kappa4=0.0)
    los, herding = line_of_sight(metric_graph(positions, shep.r_s), shep.n_sectors, shep.heading)
    zero = VirtualCentre(np.zeros_like(positions), np.zeros_like(positions), np.zeros_like(positions))
    expected = shepherding_acceleration(positions, velocities, los, herding, zero, shep)
    np.testing.assert_allclose(EarlierLawController()(state, DT), expected, rtol=1e-12, atol=1e-12)


def test_earlier_law_metric_variant_sums_over_all_neighbours():
    rng = np.random.default_rng(4)
    positions = rng.uniform(0.0, 10.0, size=(30, 2))
    state = SwarmState(positions, np.zeros((30, 2)))
    metric = EarlierLawController(EarlierLawParams(neighbours="metric"))
    u = metric(state, DT)
    law = metric.law
    offsets = positions[None, :, :] - positions[:, None, :]
    r = np.linalg.norm(offsets, axis=2)
    near = (r > 0) & (r < law.r_s)
    force = np.where(near, pair_force(np.where(near, r, 1.0), law) / np.where(near, r, 1.0), 0.0)
    np.testing.assert_allclose(u, np.einsum("ij,ijd->id", force, offsets), rtol=1e-10, atol=1e-12)
    assert metric.name == "earlier_law_reconstructed_metric"
    assert EarlierLawController().name == "earlier_law_reconstructed"


def test_earlier_law_params_validation():
    with pytest.raises(ValueError, match=r"EarlierLawParams\.r_comm"):
        EarlierLawParams(r_safe=1.5, r_comm=3.0)
    with pytest.raises(ValueError, match=r"EarlierLawParams\.neighbours"):
        EarlierLawParams(neighbours="voronoi")


# ---------------------------------------------------------------- both: permutation equivariance

CONTROLLERS = {
    "olfati": lambda: OlfatiController(),
    "olfati_alg2": lambda: OlfatiController(OlfatiParams(algorithm=2)),
    "earlier_los": lambda: EarlierLawController(),
    "earlier_metric": lambda: EarlierLawController(EarlierLawParams(neighbours="metric")),
}


@pytest.mark.parametrize("kind", sorted(CONTROLLERS))
@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 30), seed=st.integers(0, 2**32 - 1))
def test_permutation_equivariance(kind, n, seed):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0.0, 15.0, size=(n, 2))
    velocities = rng.normal(size=(n, 2))
    perm = rng.permutation(n)
    a, b = CONTROLLERS[kind](), CONTROLLERS[kind]()
    state, permuted = SwarmState(positions, velocities), SwarmState(positions[perm], velocities[perm])
    a.reset(state)
    b.reset(permuted)
    np.testing.assert_allclose(b(permuted, DT), a(state, DT)[perm], rtol=1e-9, atol=1e-9)
