"""What one drone senses and hears: the fixed-size local observation and its named layout.

The layout is shared by the environments (which build observations) and the scripted policies (which read
them), so it lives here, free of simulator and RL-library imports. Every quantity is in swarm units
(world metres divided by the env's ``scale``; metres, m/s, m/s² for the paper's scale 1) and horizontal
vectors are world-frame (ENU x, y). Sector k holds the nearest metric neighbour whose bearing lies in
``[k·2π/m, (k+1)·2π/m)`` from +x (the fixed heading of SPEC A12), i.e. the line-of-sight neighbour of
eqs. 10–11.

    layout = ObservationLayout()
    obs = build_observations(layout, velocities, altitude_error, centre, los, herding, alive)   # (n, 41)
    layout.get(obs, "sector_rel_pos")                                                          # (n, 6, 2)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from herdsim.controllers.base import check_range
from herdsim.controllers.graph import NeighbourGraph, edge_sectors
from herdsim.controllers.graph_kernels import fill_observations
from herdsim.controllers.negotiation import VirtualCentre

OBS_LIMIT = 1.0e6
"""Bound of the unbounded observation entries (swarm units); values are clipped to ±this so that every
observation lies in a finite Box. A drone this far off has long left the arena."""


@dataclass(frozen=True)
class ObservationLayout:
    """Named slices of the ``(obs_dim,)`` float32 observation vector (41 entries for m = 6).

    Fields, in order (shape; unit):

    - ``velocity`` (3,; m/s): own velocity (vx, vy, vz).
    - ``altitude_error`` (1,; m): z − z_ref.
    - ``centre_offset`` (2,; m): p̂_i − p_i, the negotiated virtual centre relative to the drone.
    - ``centre_velocity`` (2,; m/s): v̂_i − v_i.
    - ``centre_acceleration`` (2,; m/s²): â_i, the negotiated centre acceleration (eq. 14 feeds it forward).
    - ``sector_rel_pos`` (m, 2; m): p_j − p_i of the line-of-sight neighbour j in each sector (0 if none).
    - ``sector_rel_vel`` (m, 2; m/s): v_j − v_i of that neighbour (0 if none).
    - ``sector_present`` (m,; 0/1): 1 where the sector holds a neighbour.
    - ``herding`` (1,; 0/1): the role flag ς_i (1: fewer than m sectors occupied, a boundary drone).
    """

    n_sectors: int = 6
    """Number m of vision sectors (at least 3)."""

    def __post_init__(self) -> None:
        check_range("ObservationLayout", "n_sectors", self.n_sectors, 3)

    @functools.cached_property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Field name → per-drone shape, in layout order."""
        m = self.n_sectors
        return {
            "velocity": (3,), "altitude_error": (1,), "centre_offset": (2,), "centre_velocity": (2,),
            "centre_acceleration": (2,), "sector_rel_pos": (m, 2), "sector_rel_vel": (m, 2),
            "sector_present": (m,), "herding": (1,),
        }

    @functools.cached_property
    def slices(self) -> dict[str, slice]:
        """Field name → slice of the flat observation."""
        out, start = {}, 0
        for name, shape in self.shapes.items():
            size = int(np.prod(shape))
            out[name] = slice(start, start + size)
            start += size
        return out

    @functools.cached_property
    def sector_columns(self) -> np.ndarray:
        """``(m, 5)`` int64: the columns of sector k's relative position (x, y), relative velocity (x, y)
        and presence flag in the flat observation."""
        s, k = self.slices, np.arange(self.n_sectors)[:, None]
        first = np.array([s["sector_rel_pos"].start, s["sector_rel_pos"].start + 1, s["sector_rel_vel"].start,
                          s["sector_rel_vel"].start + 1, s["sector_present"].start])
        return first + k * np.array([2, 2, 2, 2, 1])

    @property
    def size(self) -> int:
        """Length obs_dim of the flat observation."""
        return self.slices["herding"].stop

    @property
    def flags(self) -> tuple[str, ...]:
        """Fields whose entries are 0/1 flags (bounded in [0, 1])."""
        return ("sector_present", "herding")

    def get(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The field ``name`` of ``(..., obs_dim)`` observations, as a ``(..., *shape)`` view."""
        return obs[..., self.slices[name]].reshape(*obs.shape[:-1], *self.shapes[name])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` float32 ``(obs_dim,)`` arrays: [0, 1] for flags, ±:data:`OBS_LIMIT` otherwise."""
        low = np.full(self.size, -OBS_LIMIT, dtype=np.float32)
        high = np.full(self.size, OBS_LIMIT, dtype=np.float32)
        for name in self.flags:
            low[self.slices[name]] = 0.0
            high[self.slices[name]] = 1.0
        return low, high

    def describe(self) -> str:
        """One line per field: ``name [start:stop] shape`` (for env cards and ``herdsim list``)."""
        rows = (f"{name:<20} [{s.start}:{s.stop}] {self.shapes[name]}" for name, s in self.slices.items())
        return "\n".join(rows)


def build_observations(
    layout: ObservationLayout,
    velocities: np.ndarray,
    altitude_error: np.ndarray,
    centre: VirtualCentre,
    positions: np.ndarray,
    los: NeighbourGraph,
    herding: np.ndarray,
    alive: np.ndarray,
    heading: float = 0.0,
    measured_relative: np.ndarray | None = None,
) -> np.ndarray:
    """Every drone's observation at once (no loop over drones).

    Args:
        layout: the layout to fill.
        velocities: ``(n, 3)`` velocities, swarm units.
        altitude_error: ``(n,)`` z − z_ref, swarm units.
        centre: negotiated estimates with ``(n, 2)`` p̂, v̂, â.
        positions: ``(n, 2)`` horizontal positions, swarm units.
        los: line-of-sight graph over the n drones (from ``line_of_sight`` with ``layout.n_sectors``).
        herding: ``(n,)`` bool role flags ς.
        alive: ``(n,)`` bool; rows of other drones are all zero.
        heading: sector origin θ in rad (as given to ``line_of_sight``); used only where ``los`` carries no
            ``sector`` (a graph not made by ``line_of_sight``).
        measured_relative: ``(e, 2)`` measured v_j − v_i of the ``los`` edges (None: from ``velocities``).

    Returns:
        ``(n, obs_dim)`` float32, a new array, clipped to ±:data:`OBS_LIMIT`.
    """
    obs = np.empty((velocities.shape[0], layout.size), dtype=np.float32)
    relative = np.zeros((0, 2)) if measured_relative is None else np.asarray(measured_relative, dtype=float)
    sector = edge_sectors(los, layout.n_sectors, heading)

    def rows(x: np.ndarray, dtype: type = float) -> np.ndarray:
        return np.ascontiguousarray(x, dtype=dtype)

    fill_observations(rows(velocities), rows(altitude_error), rows(centre.p_hat), rows(centre.v_hat),
                      rows(centre.a_hat), rows(positions), rows(herding, bool), rows(alive, bool), los.i, los.j,
                      rows(los.offset), sector, rows(relative), layout.sector_columns,
                      layout.slices["herding"].start, OBS_LIMIT, obs)
    return obs
