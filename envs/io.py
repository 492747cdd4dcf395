"""Result files written atomically: a temporary file in the same folder, then ``os.replace``.

A crash never leaves a half-written result that looks complete, and an unwritable destination fails
before any work is done with a message naming the path.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np


class UserInputError(ValueError):
    """What the user asked for cannot be done as given (a bad option value, a damaged result file): the
    command line reports it in one line with exit status 2. Its message names the option or the file, the
    value, and how to fix it. A ``ValueError`` subclass, so library callers may catch either."""


class MissingDependencyError(ModuleNotFoundError):
    """An optional dependency a requested feature needs is not installed; the message says what to install.
    The command line reports it in one line with exit status 2 (any other ``ImportError`` is a bug and
    keeps its traceback)."""


def progress_line(line: str) -> None:
    """One line of progress on stderr, beside tqdm's bars (absl leaves the root logger at WARNING)."""
    print(line, file=sys.stderr, flush=True)


@contextlib.contextmanager
def user_input(where: str = "") -> Iterator[None]:
    """Turn a ``ValueError`` raised while validating user input (building configurations from options or
    files) into a :class:`UserInputError`, prefixed with ``where`` (e.g. ``"--config 'a.toml': "``).

    Use it only around validation, never around a run: a ``ValueError`` from the run itself is a
    programming error and must keep its traceback."""
    try:
        yield
    except ValueError as err:
        message = " ".join(str(err).split())
        if isinstance(err, UserInputError) and message.startswith(where):
            raise
        raise UserInputError(message if message.startswith(where) else f"{where}{message}") from err


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` (a folder) if needed and check it is writable; ``OSError`` says which path and why."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(f"cannot create output folder {str(folder)!r}: {err.strerror}; choose another --out") from err
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OSError(f"output folder {str(folder)!r} is not writable; choose another --out")
    return folder


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``, on error removed."""
    target = Path(path)
    ensure_writable_dir(target.parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix, dir=target.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; results are ordinary files
    try:
        yield Path(tmp)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | os.PathLike, obj: object) -> None:
    """Write ``obj`` as indented JSON atomically (NaN written as null)."""
    write_text(path, json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n")


def write_npz(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """Write compressed arrays atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _jsonable(obj: object) -> object:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (float, np.floating)):
        return None if not np.isfinite(obj) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
