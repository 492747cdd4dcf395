"""Metric and line-of-sight neighbours (SPEC §1, §3)."""

import numpy as np
import pytest
from conftest import hex_lattice
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from herdsim.controllers.graph import connected_components, line_of_sight, metric_graph, sector_table


def test_metric_graph_matches_brute_force(rng):
    p = rng.uniform(0, 30, (120, 2))
    g = metric_graph(p, 8.4)
    dense = cdist(p, p)
    expected = {(a, b) for a, b in zip(*np.nonzero((dense < 8.4) & (dense > 0)), strict=True)}
    assert set(zip(g.i.tolist(), g.j.tolist(), strict=True)) == expected
    assert np.all(np.diff(g.i) >= 0)
    np.testing.assert_allclose(g.offset, p[g.j] - p[g.i])
    np.testing.assert_allclose(g.distance, dense[g.i, g.j])
    np.testing.assert_allclose(g.azimuth, np.arctan2(g.offset[:, 1], g.offset[:, 0]))
    np.testing.assert_array_equal(g.degree, ((dense < 8.4).sum(1) - 1))


def test_metric_graph_is_strict_at_the_sensing_range():
    g = metric_graph(np.array([[0.0, 0.0], [8.4, 0.0]]), 8.4)
    assert g.i.size == 0


@pytest.mark.parametrize("rotation", [0.0, np.pi / 6])
def test_hexagonal_lattice_interior_is_herded_and_boundary_herding(rotation):
    p = hex_lattice(rings=3, spacing=2.0, rotation=rotation)
    los, herding = line_of_sight(metric_graph(p, 8.4), n_sectors=6)
    radius = np.linalg.norm(p, axis=1)
    interior = radius < 2.0 * 2 - 1e-6  # rings 0 and 1: every sector has a neighbour
    boundary = radius > 2.0 * 3 * np.sqrt(3) / 2 - 1e-6  # the outer ring
    assert np.all(np.bincount(los.i, minlength=len(p))[interior] == 6)
    assert not herding[interior].any()
    assert herding[boundary].all()
    assert np.bincount(los.i, minlength=len(p)).max() <= 6


def test_line_of_sight_keeps_nearest_in_each_sector():
    p = hex_lattice(rings=2, spacing=2.0, rotation=np.pi / 6)  # first ring sits mid-sector
    los, _ = line_of_sight(metric_graph(p, 8.4))
    centre = int(np.argmin(np.linalg.norm(p, axis=1)))
    mine = los.distance[los.i == centre]
    np.testing.assert_allclose(np.sort(mine), 2.0)  # the six nearest, one per sector
    table = sector_table(los)
    assert sorted(table[centre].tolist()) == sorted(los.j[los.i == centre].tolist())


def test_sectors_are_half_open_and_follow_heading():
    p = np.array([[0.0, 0.0], [1.0, 0.0]])  # neighbour at azimuth exactly 0
    los, _ = line_of_sight(metric_graph(p, 8.4), n_sectors=6)
    assert sector_table(los)[0, 0] == 1  # angle 0 belongs to sector [0, 60°)
    los, _ = line_of_sight(metric_graph(p, 8.4), n_sectors=6, heading=np.pi / 2)
    assert sector_table(los, heading=np.pi / 2)[0, 4] == 1  # relative bearing −90° = 270° → sector 4


def test_connected_components_counts_clusters(rng):
    p = np.vstack([rng.uniform(0, 5, (10, 2)), rng.uniform(100, 105, (10, 2))])
    count, labels = connected_components(metric_graph(p, 8.4))
    assert count == 2 and len(set(labels[:10])) == 1


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 40), st.integers(0, 2**31 - 1))
def test_line_of_sight_is_permutation_equivariant(n, seed):
    r = np.random.default_rng(seed)
    p = r.uniform(0, 15, (n, 2))
    perm = r.permutation(n)
    los, herding = line_of_sight(metric_graph(p, 8.4))
    los_p, herding_p = line_of_sight(metric_graph(p[perm], 8.4))
    np.testing.assert_array_equal(herding_p, herding[perm])
    edges = {(perm[a], perm[b]) for a, b in zip(los_p.i, los_p.j, strict=True)}
    assert edges == set(zip(los.i.tolist(), los.j.tolist(), strict=True))
