"""Shared fixtures: small deterministic swarms."""

import numpy as np
import pytest


def hex_lattice(rings: int, spacing: float, rotation: float = 0.0) -> np.ndarray:
    """Hexagonal lattice disc: the centre plus ``rings`` rings, ``(1 + 3 rings (rings + 1), 2)`` points."""
    pts = []
    for q in range(-rings, rings + 1):
        for r in range(max(-rings, -q - rings), min(rings, -q + rings) + 1):
            pts.append((spacing * (q + r / 2.0), spacing * r * np.sqrt(3) / 2.0))
    p = np.array(pts)
    c, s = np.cos(rotation), np.sin(rotation)
    return p @ np.array([[c, s], [-s, c]])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
