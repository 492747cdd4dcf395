"""The result store: rows appended to ``results.csv`` as cells finish, ``results.json`` at the run's start
and end, resumption, and the checks that refuse results made under other options."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

from herdsim.envs.io import UserInputError, ensure_writable_dir, write_json
from herdsim.scripts.bench.grid import FORMAT, LEGACY_DEFAULTS, ROW_FIELDS, EpisodeOptions, Grid


class ResultStore:
    """Append-only ``results.csv`` (one flushed row per cell) plus ``results.json`` (options, grid and rows),
    written atomically when the store opens and when it closes.

    Everything already in the folder is read and checked before anything is written: a folder whose
    ``results.csv`` holds no result row (absent, empty, only a header, or a row cut off by a kill) counts
    as empty, whatever its ``results.json`` says; otherwise the rows must parse and ``results.json`` must
    say they were made with the grid's episode options.

    Args:
        folder: output folder (created if needed).
        grid: the grid being run; its episode options must match those of any results already there.
        meta: extra plain values for ``results.json`` (e.g. the command line).
        force: discard existing results instead of resuming.

    Raises:
        UserInputError: existing results were made under other episode options, their ``results.json``
            is missing or damaged, or ``results.csv`` has other columns or a damaged line; the message
            names the file (and line) and how to go on. The files are left as they were.
    """

    def __init__(self, folder: str | os.PathLike, grid: Grid, meta: Mapping[str, Any] | None = None,
                 force: bool = False) -> None:
        self.folder = ensure_writable_dir(folder)
        self.csv_path, self.json_path = self.folder / "results.csv", self.folder / "results.json"
        self.grid, self.meta = grid, dict(meta or {})
        self._fh: io.TextIOWrapper | None = None
        if force:
            for path in (self.csv_path, self.json_path):
                path.unlink(missing_ok=True)
        rows, columns, cut = self._read_rows()  # checks, changes nothing
        if rows:
            self._check_options(len(rows))
        self.rows = rows
        if not rows:  # nothing stored: start afresh (a header-only file of an earlier failed run included)
            self._rewrite([])
        elif columns != ROW_FIELDS:  # an older format: upgraded in place
            self._rewrite(rows)
        elif cut is not None:  # a row cut off by a kill: dropped, its cell reruns
            with open(self.csv_path, "r+b") as fh:
                fh.truncate(cut)
        self._fh = open(self.csv_path, "a", newline="")  # noqa: SIM115 (closed in close())
        self._writer = csv.DictWriter(self._fh, fieldnames=ROW_FIELDS)
        self._write_json()

    def _damaged(self, path: os.PathLike, problem: str, fix: str) -> UserInputError:
        return UserInputError(f"{str(path)!r} {problem}: {fix}, choose another --out, or pass --force to "
                              "discard the results there")

    def _check_options(self, count: int) -> None:
        if not self.json_path.exists():
            raise self._damaged(self.json_path, f"is missing, but it records the episode options of the {count} "
                                "results in results.csv", "restore it")
        try:
            stored = json.loads(self.json_path.read_text())
            options = stored["options"]
            if not isinstance(options, dict):
                raise TypeError("options is not a table")
        except (ValueError, KeyError, TypeError) as err:  # JSONDecodeError, UnicodeDecodeError
            raise self._damaged(self.json_path, f"is damaged ({' '.join(str(err).split())})", "restore it") from None
        stored = {**asdict(EpisodeOptions()), **options}  # options added since were at their defaults
        wanted = asdict(self.grid.options)
        if stored != wanted:
            raise UserInputError(f"the results in {str(self.folder)!r} were made with episode options {stored}, "
                                 f"not {wanted}: choose another --out, or pass --force to discard them")

    def _read_rows(self) -> tuple[list[dict[str, Any]], tuple[str, ...], int | None]:
        """The rows stored, the file's columns, and where to cut a partly written last line (a killed run;
        None if there is none). A file lacking only columns of :data:`LEGACY_DEFAULTS` (an older format)
        reads with their values. Nothing is changed on disk."""
        if not self.csv_path.exists():
            return [], ROW_FIELDS, None
        data = self.csv_path.read_bytes()
        cut = None
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            data = data[:cut]
        fix = "delete that line to rerun its cell"
        try:
            text = data.decode()
        except UnicodeDecodeError as err:
            line = data[:err.start].count(b"\n") + 1
            raise self._damaged(self.csv_path, f"line {line} is not text", fix) from None
        reader = csv.DictReader(io.StringIO(text, newline=""))
        try:
            columns = tuple(reader.fieldnames or ())
            if not columns:
                return [], ROW_FIELDS, cut
            missing = set(ROW_FIELDS) - set(columns)
            if not set(columns) <= set(ROW_FIELDS) or not missing <= set(LEGACY_DEFAULTS):
                raise UserInputError(f"{str(self.csv_path)!r} has columns {list(columns)}, not "
                                     f"{list(ROW_FIELDS)}: choose another --out, or pass --force to discard it")
            rows = []
            for raw in reader:
                if None in raw or None in raw.values():
                    count = len(columns) + len(raw.get(None) or ()) - sum(v is None for v in raw.values())
                    plural = "s" * (count != 1)
                    raise self._damaged(self.csv_path, f"line {reader.line_num} has {count} field{plural}, not "
                                        f"{len(columns)}", fix)
                try:
                    rows.append(parse_row({**{k: str(LEGACY_DEFAULTS[k]) for k in missing}, **raw}))
                except ValueError as err:
                    raise self._damaged(self.csv_path, f"line {reader.line_num}: {err}", fix) from None
        except csv.Error as err:  # e.g. a NUL byte
            raise self._damaged(self.csv_path, f"line {reader.line_num} cannot be read ({err})", fix) from None
        return list({row["key"]: row for row in rows}.values()), columns, cut

    def _rewrite(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Replace ``results.csv`` by ``rows`` in the current columns (atomically)."""
        tmp = self.csv_path.with_name(self.csv_path.name + ".tmp")
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=ROW_FIELDS)
            writer.writeheader()
            writer.writerows({name: row[name] for name in ROW_FIELDS} for row in rows)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.csv_path)

    @property
    def done(self) -> set[str]:
        """Keys of the stored cells."""
        return {row["key"] for row in self.rows}

    def append(self, row: Mapping[str, Any]) -> None:
        """Store one cell's row: its CSV line, flushed to disk (``results.json`` is written at :meth:`close`)."""
        self._writer.writerow({name: row[name] for name in ROW_FIELDS})
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows.append(dict(row))

    def _write_json(self) -> None:
        write_json(self.json_path, {"format": FORMAT, "options": asdict(self.grid.options),
                                    "grid": self.grid.describe(), **self.meta, "rows": self.rows})

    def close(self) -> None:
        """Write ``results.json`` with every row and close the CSV (idempotent)."""
        if self._fh is None or self._fh.closed:
            return
        self._fh.close()
        self._write_json()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_INTS = frozenset({"n", "seed", "collisions", "lost", "failed", "alive", "success", "fragmented", "steps"})
_TEXTS = frozenset({"key", "policy", "task", "scenario", "backend"})


def parse_row(raw: Mapping[str, str]) -> dict[str, Any]:
    """A CSV row back to typed values (ints for identity fields and counts, floats otherwise).

    Raises:
        ValueError: a value that does not parse, naming its column.
    """
    row: dict[str, Any] = {}
    for name in ROW_FIELDS:
        value = raw[name]
        try:
            if name in _TEXTS:
                row[name] = value
            elif name in _INTS:
                row[name] = int(value)
            else:
                row[name] = float(value)
        except (TypeError, ValueError):
            kind = "an integer" if name in _INTS else "a number"
            raise ValueError(f"column {name!r} holds {value!r}, not {kind}") from None
    return row


# ------------------------------------------------------------------------------------------------
# running a grid
