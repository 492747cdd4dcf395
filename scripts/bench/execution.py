"""Running a grid: local processes (workers that die with the parent, SIGTERM handling) or Ray tasks,
every finished cell stored at once."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from herdsim.envs.io import MissingDependencyError, UserInputError
from herdsim.scripts.bench.episode import run_cell
from herdsim.scripts.bench.grid import HOLD_AFTER_ENV, Cell, EpisodeOptions, Grid
from herdsim.scripts.bench.scoring import REFERENCE_FILE, ReferenceCache
from herdsim.scripts.bench.store import ResultStore


@dataclass(frozen=True)
class GridReport:
    """What :func:`run_grid` did: every row of the grid's cells, and which cells ran now."""

    rows: list[dict[str, Any]]
    ran: list[str]
    skipped: list[str]


class BenchInterrupted(KeyboardInterrupt):
    """A grid run stopped by a signal (SIGINT, or SIGTERM where :func:`stop_on_sigterm` is in force): the
    rows stored so far are kept, the running cells dropped, the workers stopped.

    Attributes:
        signum: the signal.
        kept: rows in the result folder (None until :func:`run_grid` knows).
    """

    def __init__(self, signum: int = signal.SIGINT, kept: int | None = None) -> None:
        super().__init__(f"interrupted by signal {signum}")
        self.signum, self.kept = int(signum), kept


@contextlib.contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """Within the context (main thread only), SIGTERM raises :class:`BenchInterrupted` like Ctrl-C does."""

    def handler(signum: int, frame: object) -> None:
        raise BenchInterrupted(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_grid(
    grid: Grid, out: str | os.PathLike, *, workers: int | None = None, ray: bool = False,
    ray_address: str | None = None, force: bool = False, progress: bool = True,
    meta: Mapping[str, Any] | None = None, on_row: Callable[[dict[str, Any]], None] | None = None,
) -> GridReport:
    """Run every cell of ``grid`` not yet stored in ``out`` and store each row, scored, as it arrives.

    The reference cells of the pending cells (``idle`` and shepherding on the same task, scenario, size,
    seed, backend and robustness values; :mod:`herdsim.scripts.bench.scoring`) that neither ``results.csv``
    nor ``references.csv`` holds run first, once each, each cell's two side by side: those that are grid
    cells are stored as grid rows, the others kept in ``references.csv``. A row is stored, with its
    ``idle_cost``, ``shepherding_cost`` and ``score``, once both its references are known (rows are never
    rewritten afterwards), so a kill loses the cells in flight and the few rows waiting for a reference
    still running. Rows from before the score existed have no cost and keep a NaN score.

    Args:
        grid: the grid.
        out: result folder (``results.csv``, ``results.json``).
        workers: processes (None: ``os.cpu_count()``; 1: in this process).
        ray: run the cells as Ray tasks instead (``ray.init(address=ray_address)``).
        ray_address: Ray cluster address (None: Ray's default, ``RAY_ADDRESS`` or a local cluster).
        force: discard stored results first.
        progress: show a progress bar (cells done, time left).
        meta: extra plain values stored in ``results.json``.
        on_row: called with each new row after it is stored.

    Returns:
        The rows of the grid's cells (stored and new) and the keys run now and skipped.

    Raises:
        BenchInterrupted: on Ctrl-C (or SIGTERM under :func:`stop_on_sigterm`), with ``kept`` set to the rows
            stored; the running cells are dropped and the workers stopped.
        UserInputError: bad ``workers``, or results in ``out`` that cannot be resumed (nothing is written).
    """
    from tqdm import tqdm

    check_workers(workers)
    if ray:
        _import_ray()  # a missing Ray is reported before any file is made
    hold_after = _hold_after()
    cells = grid.cells()
    with ResultStore(out, grid, meta, force=force) as store:
        if force:
            (store.folder / REFERENCE_FILE).unlink(missing_ok=True)
        references = ReferenceCache(store.folder / REFERENCE_FILE, grid.options)
        references.update(store.rows)
        done = store.done
        pending = [cell for cell in cells if cell.key not in done]
        in_grid = {cell.key for cell in pending}
        missing = references.missing(pending)  # each cell's idle and shepherding, side by side, run first
        first = {ref.key for ref in missing}
        order = missing + [cell for cell in pending if cell.key not in first]
        extra = sum(ref.key not in in_grid for ref in missing)
        ran: list[str] = []
        waiting: list[dict[str, Any]] = []  # grid rows whose references are still running
        try:
            with tqdm(total=len(cells) + extra, initial=len(cells) - len(pending), desc="bench", unit="cell",
                      disable=not progress, dynamic_ncols=True) as bar, contextlib.closing(
                          execute(order, grid.options, workers=workers, ray=ray, ray_address=ray_address)) as rows:
                for row in rows:
                    bar.update()
                    if row["key"] in first:
                        references.add(row, keep=row["key"] not in in_grid)
                    if row["key"] in in_grid:
                        waiting.append(row)
                    ready = [r for r in waiting if references.known(r)]
                    waiting = [r for r in waiting if not references.known(r)]
                    for finished in map(references.attach, ready):
                        store.append(finished)
                        ran.append(finished["key"])
                        if on_row is not None:
                            on_row(finished)
                        if hold_after is not None and len(ran) >= hold_after:
                            while True:  # the test hook: wait here to be killed
                                time.sleep(3600)
        except KeyboardInterrupt as err:
            raise BenchInterrupted(getattr(err, "signum", signal.SIGINT), kept=len(store.rows)) from None
        wanted = {cell.key for cell in cells}
        rows = [row for row in store.rows if row["key"] in wanted]
    return GridReport(rows, ran, [cell.key for cell in cells if cell.key in done])


def check_workers(workers: object) -> None:
    """``UserInputError`` unless ``workers`` is None or a whole number >= 1."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise UserInputError(f"workers = {workers!r} is invalid: give a whole number of processes >= 1 "
                             "(1: in this process), or leave it out for all cores")


def _hold_after() -> int | None:
    value = os.environ.get(HOLD_AFTER_ENV)
    return int(value) if value else None


def execute(cells: Sequence[Cell], options: EpisodeOptions, *, workers: int | None = None, ray: bool = False,
            ray_address: str | None = None, ray_init: Mapping[str, Any] | None = None
            ) -> Iterator[dict[str, Any]]:
    """Rows of ``cells`` in the order they finish: in this process, a process pool, or Ray tasks.

    When the generator stops early (an exception, Ctrl-C, or ``close()``), pool workers are killed at once,
    their running cells dropped. Workers ignore SIGINT (the parent stops them) and exit on their own when
    the parent process dies (``PR_SET_PDEATHSIG`` on Linux, and a thread that watches the parent's pid).

    Args:
        cells: what to run.
        options: shared settings.
        workers: processes (None: ``os.cpu_count()``; 1: sequential, in this process).
        ray: use Ray.
        ray_address: passed to ``ray.init(address=...)``.
        ray_init: further ``ray.init`` keywords (tests pass ``{"num_cpus": 1}``).
    """
    if not cells:
        return
    if ray:
        yield from _execute_ray(cells, options, ray_address, dict(ray_init or {}))
        return
    check_workers(workers)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers == 1 or len(cells) == 1:
        for cell in cells:
            yield run_cell(cell, options)
        return
    # spawn: a forked child of a process that already ran torch or OpenMP threads can deadlock
    pool = ProcessPoolExecutor(max_workers=min(workers, len(cells)), mp_context=get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    try:
        futures = {pool.submit(run_cell, cell, options) for cell in cells}
        while futures:
            finished, futures = wait(futures, return_when=FIRST_COMPLETED)
            for future in finished:
                yield future.result()
    except BaseException:  # Ctrl-C, SIGTERM, a failing cell, or the consumer stopped: drop what runs
        _kill_pool(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a process pool now: pending cells cancelled, workers killed and reaped."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.kill()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(10)


PR_SET_PDEATHSIG = 1


def _worker_init(parent: int | None = None) -> None:
    """One thread per worker process (the pool already uses every core); Ctrl-C left to the parent; exit
    when the parent dies."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is not None:
        _die_with_parent(parent)


def _die_with_parent(parent: int, period: float = 0.5, pdeathsig: bool = True) -> None:
    """Exit this process when ``parent`` is gone: the kernel's parent-death signal where there is one
    (Linux; ``pdeathsig``), and in any case a daemon thread that polls ``os.getppid()`` every ``period`` s."""
    if pdeathsig and sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="herdsim-parent-watch", daemon=True).start()


def _import_ray():
    try:
        import ray
    except ImportError as err:
        raise MissingDependencyError("--ray needs Ray: pip install 'herdsim[ray]' (or pip install ray)") from err
    return ray


def _execute_ray(cells: Sequence[Cell], options: EpisodeOptions, address: str | None,
                 init: dict[str, Any]) -> Iterator[dict[str, Any]]:
    ray = _import_ray()
    if not ray.is_initialized():
        ray.init(address=address, **init)
    remote = ray.remote(num_cpus=1)(run_cell)
    pending = [remote.remote(cell, options) for cell in cells]
    try:
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            yield ray.get(finished[0])
    finally:
        for ref in pending:
            ray.cancel(ref)
