"""The compiled shepherding law on observations equals the numpy formulation it replaced
(tests/oracles/policy_numpy.py) to 1e-10 before the float32 cast, on random observations: empty sectors,
neighbours at zero distance, beyond r_s and inside 2 r_b, every law variant, saturation; and it is
permutation-equivariant over drones."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import policy_numpy as oracle

from herdsim.controllers.graph_kernels import shepherding_on_observations
from herdsim.controllers.observation_layout import ObservationLayout
from herdsim.controllers.policies import ShepherdingPolicy
from herdsim.controllers.shepherding import ShepherdingParams


def _observations(rng: np.random.Generator, n: int, m: int, empty: float) -> np.ndarray:
    layout = ObservationLayout(m)
    obs = rng.normal(scale=3.0, size=(n, layout.size))
    rel_pos = layout.get(obs, "sector_rel_pos")
    rel_pos *= rng.choice([0.1, 1.0, 4.0], size=(n, m, 1))  # inside 2 r_b, around the spacing, beyond r_s
    rel_pos[0, 0] = 0.0  # a neighbour on the drone itself: r is floored at 1e-9
    present = rng.random((n, m)) >= empty
    layout.get(obs, "sector_present")[:] = present
    rel_pos[~present] = 0.0
    layout.get(obs, "sector_rel_vel")[~present] = 0.0
    layout.get(obs, "herding")[:] = rng.random((n, 1)) < 0.5
    return obs


def _kernel(obs: np.ndarray, layout: ObservationLayout, p: ShepherdingParams) -> np.ndarray:
    out = np.empty((obs.shape[0], 2))
    gains = np.array([p.kappa1, p.kappa2, p.kappa3, p.kappa4, p.epsilon, p.r_b, p.r_s, 0.0])
    shepherding_on_observations(np.ascontiguousarray(obs), layout.sector_columns, layout.slices["centre_offset"].start,
                                obs[:, layout.slices["herding"].start].copy(), gains, p.repulsion == "as_printed",
                                p.alignment == "as_printed",
                                0.0 if p.max_acceleration is None else p.max_acceleration, out)
    return out


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([1, 2, 7, 50, 1000]), m=st.integers(3, 9),
       empty=st.sampled_from([0.0, 0.5, 1.0]), repulsion=st.sampled_from(["rho", "as_printed"]),
       alignment=st.sampled_from(["one_plus_cos", "as_printed"]), limit=st.sampled_from([None, 0.5, 4.0]))
def test_kernel_equals_the_numpy_law(seed, n, m, empty, repulsion, alignment, limit):
    rng = np.random.default_rng(seed)
    obs = _observations(rng, n, m, empty)
    layout = ObservationLayout(m)
    p = ShepherdingParams(n_sectors=m, repulsion=repulsion, alignment=alignment, max_acceleration=limit)
    np.testing.assert_allclose(_kernel(obs, layout, p), oracle.shepherding_on_observations(obs, layout, p),
                               rtol=0, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 60))
def test_policy_matches_the_oracle_and_is_permutation_equivariant(seed, n):
    rng = np.random.default_rng(seed)
    obs = _observations(rng, n, 6, 0.3).astype(np.float32)
    policy = ShepherdingPolicy(ShepherdingParams(max_acceleration=4.0))
    got = policy(obs)
    assert got.dtype == np.float32 and got.shape == (n, 2)
    want = oracle.shepherding_on_observations(obs, policy.layout, policy.params)
    np.testing.assert_allclose(got, want.astype(np.float32), rtol=1e-6, atol=1e-6)
    perm = rng.permutation(n)
    np.testing.assert_array_equal(policy(obs[perm]), got[perm])
    np.testing.assert_array_equal(policy(obs.reshape(1, n, -1)), got[None])  # any leading shape
