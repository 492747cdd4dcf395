"""The leaderboard: means with 95 % t-intervals over seeds, per group of cells, as rows and Markdown.

The first column is the normalised score (:mod:`herdsim.envs.benchmark.score`: 0 = ``idle``, 1 = the
shepherding scheme, per seed against that seed's own references), then the raw metrics. Its interval, like
every other, is the two-sided Student-t interval of the mean over the seeds, mean ± t_{0.975, k−1} · s/√k
(:func:`mean_interval`; none for a single seed).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats

from herdsim.scripts.bench.grid import DEFAULT_SCENARIO, SWEEP_NAMES, SWEEPS, Grid

GROUP_FIELDS = ("task", "backend", "scenario", "n", *SWEEP_NAMES, "policy")
"""A leaderboard row aggregates the seeds of one of these combinations."""

RATE_FIELDS = ("success", "fragmented")
"""0/1 results shown as counts over the seeds."""

LEADERBOARD_COLUMNS = {
    "score": "score", "success": "intact & one group", "fragmented": "fragmented", "components": "components",
    "collisions": "collisions",
    "m1": "M1 [m]", "m2": "M2 [m]", "void": "void", "min_distance_episode": "min dist [m]",
    "settle_time": "settle [s]", "tracking_error": "track err [m]", "negotiation_pos_error": "neg. err [m]",
    "return": "return", "wall_s": "wall [s]",
}
"""Result field → leaderboard header (columns with no finite value are left out of the table)."""


def mean_interval(values: Iterable[float], level: float = 0.95) -> tuple[float, float, int]:
    """Mean and half-width of its two-sided t-interval over the finite ``values``.

    Returns:
        ``(mean, half_width, count)``; NaN mean for no finite value, NaN half-width for fewer than two.
    """
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, 0
    if x.size == 1:
        return float(x[0]), math.nan, 1
    half = float(stats.t.ppf(0.5 + level / 2.0, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean()), half, int(x.size)


def leaderboard(rows: Iterable[Mapping[str, Any]], grid: Grid | None = None) -> list[dict[str, Any]]:
    """One entry per (task, backend, scenario, n, loss, delay, noise, failure, policy): seed counts, rates and
    mean ± 95 % interval.

    Args:
        rows: cell rows (from :func:`run_grid` or ``results.csv``).
        grid: order the entries as the grid lists its values (default: order of first appearance).

    Returns:
        Entries with the group fields, ``seeds``, for each rate field ``<name>`` (a fraction) and
        ``<name>_count``, and for every other leaderboard field ``<name>`` (mean) and ``<name>_ci``
        (half-width of the 95 % interval).
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[f] for f in GROUP_FIELDS), []).append(row)
    entries = []
    for key, members in groups.items():
        entry: dict[str, Any] = dict(zip(GROUP_FIELDS, key, strict=True))
        entry["seeds"] = len(members)
        for name in LEADERBOARD_COLUMNS:
            values = [float(m[name]) for m in members]
            if name in RATE_FIELDS:
                entry[name], entry[f"{name}_count"] = float(np.mean(values)), int(sum(values))
            else:
                entry[name], entry[f"{name}_ci"], _ = mean_interval(values)
        entries.append(entry)
    if grid is not None:
        rank = {"task": grid.tasks, "backend": grid.backends, "n": grid.sizes, "policy": grid.policies,
                **{s.name: getattr(grid, s.grid) for s in SWEEPS},
                "scenario": tuple(s or DEFAULT_SCENARIO for s in grid.scenarios)}
        entries.sort(key=lambda e: tuple(_index(rank[f], e[f]) for f in GROUP_FIELDS))
    return entries


def _index(values: Sequence, value: object) -> int:
    return values.index(value) if value in values else len(values)


def leaderboard_markdown(entries: Sequence[Mapping[str, Any]]) -> str:
    """The leaderboard as a Markdown table: ``k/N`` for rates, ``mean ± half-width`` otherwise."""
    shown = [name for name in LEADERBOARD_COLUMNS
             if name in RATE_FIELDS or any(math.isfinite(e[name]) for e in entries)]
    identity = ["policy", "task", "backend", "scenario", "n"]
    swept = [name for name in SWEEP_NAMES if any(e[name] for e in entries)]  # columns of the swept axes
    identity += swept
    head = [*identity, "seeds", *(LEADERBOARD_COLUMNS[c] for c in shown)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in entries:
        cells = [f"{e[f]:g}" if f in swept else str(e[f]) for f in (*identity, "seeds")]
        for name in shown:
            if name in RATE_FIELDS:
                cells.append(f"{e[f'{name}_count']}/{e['seeds']}")
            else:
                cells.append(_format(e[name], e[f"{name}_ci"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _format(mean: float, half: float) -> str:
    if not math.isfinite(mean):
        return "—"
    digits = _digits(half if math.isfinite(half) and half > 0 else abs(mean))
    text = f"{mean:.{digits}f}"
    return text if not math.isfinite(half) else f"{text} ± {half:.{digits}f}"


def _digits(scale: float) -> int:
    """Decimals that show two significant figures of ``scale`` (0 to 3)."""
    if scale <= 0 or not math.isfinite(scale):
        return 2
    return int(min(3, max(0, 1 - math.floor(math.log10(scale)))))
