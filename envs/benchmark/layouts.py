"""Users' start positions: the one path from a file or an array into every runner.

    positions = load_positions("start.csv")          # (n, 2) or (n, 3) float, swarm units; one-line errors
    SwarmEnvConfig(n_drones=len(positions), positions=positions)   # every reset starts there

``SwarmEnvConfig.positions`` (checked by :func:`check_positions`) gives the start layout of every episode
of an env, of the batched core and of the runners built on it (``herdsim fly --positions FILE``). The
first two columns are the horizontal start positions; a third column is accepted (a saved frame of a
trajectory) and not used: start heights are the task's (the ground for a take-off, the cruise altitude for
an airborne start).
"""

from __future__ import annotations

import os

import numpy as np

LAYOUT_SUFFIXES = (".npy", ".csv")
"""File types :func:`load_positions` reads."""


def as_positions(value: object, n: int | None = None, what: str = "positions") -> np.ndarray:
    """``value`` as an ``(n, 2)`` or ``(n, 3)`` float array of finite numbers (a new array).

    ``ValueError`` on one line naming ``what`` and the problem otherwise (``n`` None: any count >= 2).
    """
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        raise ValueError(f"{what} = {value!r} is invalid: give an (n, 2) or (n, 3) array of start positions")
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as err:  # ragged nested sequences
        raise ValueError(f"{what} is not an (n, 2) or (n, 3) array: {' '.join(str(err).split())}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{what} must hold real numbers (int or float), got dtype {arr.dtype}")
    count = "n" if n is None else str(n)
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or (n is not None and arr.shape[0] != n) or arr.shape[0] < 2:
        raise ValueError(f"{what} has shape {arr.shape}: it must be ({count}, 2) or ({count}, 3), one row per drone"
                         + ("" if n is None else f" (n_drones = {n})") + ", at least 2 rows")
    arr = arr.astype(float)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise ValueError(f"{what}: row {int(np.flatnonzero(bad)[0])} is not finite (NaN or inf)")
    return arr


def closest_pair(positions: np.ndarray) -> tuple[int, int, float]:
    """``(i, j, distance)`` of the two closest horizontal positions (``(n, ≥2)`` array), i < j."""
    from scipy.spatial import cKDTree

    xy = np.asarray(positions, dtype=float)[:, :2]
    distance, index = cKDTree(xy).query(xy, k=2)
    i = int(np.argmin(distance[:, 1]))
    j = int(index[i, 1])
    return min(i, j), max(i, j), float(distance[i, 1])


def check_spacing(positions: np.ndarray, minimum: float, what: str = "positions", name: str = "the minimum") -> None:
    """``ValueError`` naming the pair when two start positions are closer than ``minimum`` horizontally."""
    if minimum <= 0.0:
        return
    i, j, d = closest_pair(positions)
    if d < minimum:
        raise ValueError(f"{what}: drones {i} and {j} start {d:.3g} apart, closer than {name} ({minimum:g})")


def load_positions(path: str | os.PathLike) -> np.ndarray:
    """Start positions from a ``.npy`` file (a 2-D array) or a ``.csv`` file (numbers only, comma-separated,
    one row per drone, an optional header line of names), ``(n, 2)`` or ``(n, 3)``, in swarm units.

    Raises:
        FileNotFoundError: no such file.
        ValueError: one line naming the file and the problem (suffix, format, shape, a non-finite value).
    """
    name = str(path)
    suffix = os.path.splitext(name)[1].lower()
    if suffix not in LAYOUT_SUFFIXES:
        raise ValueError(f"positions file {name!r}: unknown type {suffix or '(no suffix)'!r}; give a .npy or .csv file")
    if not os.path.isfile(name):
        raise FileNotFoundError(f"positions file {name!r} not found")
    try:
        data = np.load(name, allow_pickle=False) if suffix == ".npy" else _read_csv(name)
    except (ValueError, OSError, EOFError, UnicodeDecodeError) as err:
        raise ValueError(f"positions file {name!r} cannot be read as {suffix}: {' '.join(str(err).split())}") from None
    try:
        return as_positions(data, what="its array")
    except ValueError as err:
        raise ValueError(f"positions file {name!r}: {err}") from None


def _read_csv(name: str) -> np.ndarray:
    with open(name, encoding="utf-8") as fh:
        lines = [line.strip() for line in fh if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise ValueError("the file holds no rows")
    rows = []
    for k, line in enumerate(lines):
        cells = [c.strip() for c in line.split(",")]
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            if k == 0 and not any(_is_number(c) for c in cells):  # a header of column names
                continue
            raise ValueError(f"line {k + 1} {line[:60]!r} is not a row of numbers") from None
    widths = {len(r) for r in rows}
    if len(widths) > 1:
        raise ValueError(f"rows have different numbers of columns ({sorted(widths)})")
    return np.array(rows, dtype=float).reshape(len(rows), -1)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


__all__ = ["LAYOUT_SUFFIXES", "as_positions", "check_spacing", "closest_pair", "load_positions"]
