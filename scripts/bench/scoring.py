"""The normalised score in the harness: each cell's reference episodes (``idle`` and shepherding on the same
task, scenario, size, seed, backend and robustness values), run once through :func:`run_cell` and cached.

    cache = ReferenceCache()                           # in memory; ReferenceCache(path) also keeps a CSV
    row = score_episode(Cell("learned", "aggregate", None, 20, 0, "pointmass"), EpisodeOptions(), policy=actor)
    row["score"], row["cost"], row["idle_cost"], row["shepherding_cost"]

The cost and the score are :mod:`herdsim.envs.benchmark.score`'s. A grid (:func:`~herdsim.scripts.bench.
execution.run_grid`) first runs the reference cells it does not hold yet, keeps those that are not grid cells
in ``references.csv`` beside ``results.csv`` (so a resumed or extended run does not rerun them), stores those
that are as grid rows, and attaches the score to every row as it is stored.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from herdsim.controllers.policies import Policy
from herdsim.envs.benchmark.score import REFERENCE_POLICIES, SCORED_TASKS, normalised_score
from herdsim.scripts.bench.episode import run_cell
from herdsim.scripts.bench.grid import DEFAULT_SCENARIO, ROW_FIELDS, Cell, EpisodeOptions
from herdsim.scripts.bench.store import parse_row

REFERENCE_FILE = "references.csv"
"""The reference rows a grid ran that are not its own cells, beside ``results.csv``."""


def reference_cells(cell: Cell) -> tuple[Cell, ...]:
    """The cells whose costs define ``cell``'s score 0 and 1 (none for tasks without a score)."""
    if cell.task not in SCORED_TASKS:
        return ()
    return tuple(replace(cell, policy=policy) for policy in REFERENCE_POLICIES)


class ReferenceCache:
    """The rows of reference episodes by cell key.

    One cache holds the references of one set of episode options (the keys do not name them): a grid's
    result folder is already tied to its options, and :func:`score_episode` refuses a cache made under
    other ones.

    Args:
        path: a ``references.csv`` to read and append to (None: memory only). Its rows are a cache: a line
            that does not parse (a run killed while writing it) is skipped, and its cell runs again.
        options: the episode options of the references (None: set by the first :func:`score_episode`).
    """

    def __init__(self, path: str | os.PathLike | None = None, options: EpisodeOptions | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.options = options
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path is not None and self.path.exists():
            with open(self.path, newline="") as fh:
                for raw in csv.DictReader(fh):
                    try:
                        row = parse_row(raw)
                    except (KeyError, TypeError, ValueError):
                        continue
                    self.rows[row["key"]] = row

    def update(self, rows: Iterable[Mapping[str, Any]]) -> None:
        """Know the reference rows among ``rows`` (e.g. a grid's own idle and shepherding rows), in memory."""
        for row in rows:
            if row["policy"] in REFERENCE_POLICIES and row["task"] in SCORED_TASKS:
                self.rows[row["key"]] = dict(row)

    def missing(self, cells: Iterable[Cell]) -> list[Cell]:
        """The reference cells of ``cells`` not known yet, each once, in order."""
        wanted = {ref.key: ref for cell in cells for ref in reference_cells(cell)}
        return [ref for key, ref in wanted.items() if key not in self.rows]

    def add(self, row: Mapping[str, Any], keep: bool = True) -> None:
        """Know a reference row; ``keep``: also append it to the file (if any), flushed."""
        self.rows[row["key"]] = dict(row)
        if keep and self.path is not None:
            new = not self.path.exists() or self.path.stat().st_size == 0
            with open(self.path, "a", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=ROW_FIELDS)
                if new:
                    writer.writeheader()
                writer.writerow({name: row[name] for name in ROW_FIELDS})

    def known(self, row: Mapping[str, Any]) -> bool:
        """Whether both references of a row's cell are known (always, for tasks without a score)."""
        return all(ref.key in self.rows for ref in reference_cells(cell_of(row)))

    def costs(self, cell: Cell | Mapping[str, Any]) -> tuple[float, float]:
        """``(idle_cost, shepherding_cost)`` of a cell (or a row); NaN where a reference is not known."""
        if isinstance(cell, Mapping):
            cell = cell_of(cell)
        out = []
        for ref in reference_cells(cell) or (None, None):
            row = None if ref is None else self.rows.get(ref.key)
            out.append(math.nan if row is None else float(row["cost"]))
        return out[0], out[1]

    def attach(self, row: Mapping[str, Any]) -> dict[str, Any]:
        """``row`` with ``idle_cost``, ``shepherding_cost`` and ``score`` filled from the references."""
        idle, shepherding = self.costs(row)
        return {**row, "idle_cost": idle, "shepherding_cost": shepherding,
                "score": normalised_score(float(row["cost"]), idle, shepherding)}


def cell_of(row: Mapping[str, Any]) -> Cell:
    """The cell a row was made by (its key fields)."""
    values = {f.name: row[f.name] for f in fields(Cell)}
    values["scenario"] = None if values["scenario"] == DEFAULT_SCENARIO else values["scenario"]
    return Cell(**values)


def score_episode(cell: Cell, options: EpisodeOptions, policy: Policy | None = None,
                  cache: ReferenceCache | None = None) -> dict[str, Any]:
    """Run one episode through the harness and score it against its cell's references.

    Args:
        cell: the task, scenario, size, seed, backend and robustness values (``cell.policy`` labels the row;
            it names the policy that runs unless ``policy`` is given).
        options: the episode options (the references run under the same ones).
        policy: a policy object to run instead of the named one (reset by the harness at the start).
        cache: where the reference rows are kept between calls (None: a fresh in-memory cache, so the two
            references run every call; pass one cache to score many policies or seeds).

    Returns:
        The bench row (:data:`~herdsim.scripts.bench.grid.ROW_FIELDS`) with ``cost``, ``idle_cost``,
        ``shepherding_cost`` and ``score``.
    """
    cache = ReferenceCache(options=options) if cache is None else cache
    if cache.options is None:
        cache.options = options
    elif cache.options != options:
        raise ValueError(f"this ReferenceCache holds references made with {cache.options}, not {options}: use "
                         "one cache per set of episode options")
    for ref in cache.missing([cell]):
        cache.add(run_cell(ref, options))
    row = cache.rows.get(cell.key) if policy is None else None  # a reference cell is its own reference
    return cache.attach(row if row is not None else run_cell(cell, options, policy=policy))
