"""The numpy shepherding law on observations that the compiled kernel replaced (test oracle only)."""

from __future__ import annotations

import numpy as np
from oracles.law_numpy import alignment_weight, pair_force

from herdsim.controllers.observation_layout import ObservationLayout
from herdsim.controllers.shepherding import ShepherdingParams, saturate


def shepherding_on_observations(obs: np.ndarray, layout: ObservationLayout, p: ShepherdingParams,
                                herding: np.ndarray | None = None) -> np.ndarray:
    """``(n, obs_dim)`` → ``(n, 2)`` float64 accelerations (``herding``: ``(n,)`` roles instead of the obs')."""
    get = layout.get
    obs = np.asarray(obs, dtype=np.float64)
    rel_pos, rel_vel = get(obs, "sector_rel_pos"), get(obs, "sector_rel_vel")  # (n, m, 2)
    present = get(obs, "sector_present") > 0.5  # (n, m)
    r = np.maximum(np.sqrt(np.einsum("nmd,nmd->nm", rel_pos, rel_pos)), 1e-9)
    attract = np.where(present, pair_force(r, p) / r, 0.0)
    align = np.where(present, alignment_weight(r, p), 0.0)
    f_inter = np.einsum("nm,nmd->nd", attract, rel_pos)
    f_align = np.einsum("nm,nmd->nd", align, rel_vel)
    roles = get(obs, "herding") if herding is None else np.asarray(herding, dtype=float)[:, None]
    f_herd = (p.kappa3 * roles * get(obs, "centre_offset") + p.kappa4 * get(obs, "centre_velocity")
              + get(obs, "centre_acceleration"))
    return saturate(f_inter + f_herd + f_align, p.max_acceleration)
