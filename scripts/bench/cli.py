"""``herdsim bench``: compare policies on the same scenarios, seeds and metrics; a leaderboard and plots.

    herdsim bench --policies shepherding olfati earlier_law ppo --sizes 10 20 50 --seeds 0-19
    herdsim bench --config bench.toml              # the same options as a TOML file (flags override it)
    herdsim bench ... --ray --ray-address auto     # the same grid as Ray tasks on a cluster
    herdsim bench --policies shepherding olfati --losses 0 0.3 --delays 0 0.1 --noises 0 0.2 \
        --failure-fractions 0 0.1 0.2             # robustness: degradation curves per swept value

Files in ``--out``: ``results.csv`` (one row per cell, flushed as each finishes) and ``results.json``
(options, grid and rows, written atomically when the run starts and ends), ``references.csv`` (the idle and
shepherding reference episodes of the normalised score that are not grid cells), ``leaderboard.md`` /
``leaderboard.json`` (the mean normalised score and the raw metrics with 95 % t-intervals over seeds),
``size_<task>_<backend>_<scenario>.png`` (metrics against swarm size, one line per policy),
``degradation_[<axis>_]<task>_<backend>_<scenario>_n<n>.png`` for every robustness axis the grid sweeps
(success, components, negotiation error, collisions and tracking error against the packet loss — no axis in
the name —, the delay, the noise or the failure fraction, one line per policy), ``fragmentation.png``, and
``videos/<cell>.mp4`` for the cells chosen with ``--video``.
Rerunning the same command resumes: finished cells are skipped. A grid holds at most
:data:`~herdsim.scripts.bench.grid.MAX_CELLS` cells. Every option, the TOML file and the
``--video`` filters are checked before anything is written or run; SIGTERM or Ctrl-C stops the workers,
keeps the finished cells and says so in one line (exit status 128 + the signal).

A TOML file holds the same names as the flags, with underscores (``policies``, ``tasks``, ``scenarios``,
``sizes``, ``seeds`` as a list or ``"0-19"``, ``backends``, ``losses``, ``delays``, ``noises``,
``failure_fractions``, ``failure_time``, ``episode_seconds``, ``control_rate_hz``, ``out``, ``workers``,
``ray``, ``ray_address``, ``video``), at the top level or in a ``[bench]`` table.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from herdsim.envs.io import (
    MissingDependencyError,
    UserInputError,
    ensure_writable_dir,
    user_input,
    write_json,
    write_text,
)
from herdsim.scripts.bench.episode import run_cell
from herdsim.scripts.bench.execution import BenchInterrupted, check_workers, run_grid, stop_on_sigterm
from herdsim.scripts.bench.grid import BASE_POLICIES, DEFAULT_SCENARIO, LEARNED_PREFIX, SWEEP_NAMES, SWEEPS, Cell, Grid
from herdsim.scripts.bench.leaderboard import RATE_FIELDS, leaderboard, leaderboard_markdown

log = logging.getLogger(__name__)

RUN_KEYS = ("out", "workers", "ray", "ray_address", "video")
"""Settings of a run (not of the grid) that a TOML file may also hold."""

DEFAULTS: dict[str, Any] = {"out": "results/bench", "workers": None, "ray": False, "ray_address": None,
                            "video": []}

SIZE_METRICS = {"score": "normalised score", "success": "intact & one group [fraction]", "m1": "M1 uniformity [m]",
                "m2": "M2 radius [m]", "return": "return per drone"}
"""Panels of the size plot: result field → axis label."""

DEGRADATION_METRICS = {"success": "intact & one group [fraction]", "components": "components",
                       "negotiation_pos_error": "negotiation error [m]", "collisions": "collisions",
                       "tracking_error": "tracking error [m]"}
"""Panels of the degradation plots (metrics against a swept robustness value, :data:`SWEEPS`)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="TOML file with the grid and run options")
    parser.add_argument("--policies", nargs="+", default=None,
                        help=f"policies: {', '.join(BASE_POLICIES)} or {LEARNED_PREFIX}<checkpoint.pt> "
                             "(default: shepherding olfati earlier_law ppo)")
    parser.add_argument("--tasks", nargs="+", default=None, help="tasks (default: aggregate)")
    parser.add_argument("--scenarios", nargs="+", default=None,
                        help=f"initial layouts, or '{DEFAULT_SCENARIO}' for each task's own (default)")
    parser.add_argument("--sizes", nargs="+", type=int, default=None, help="swarm sizes n (default: 20)")
    parser.add_argument("--seeds", nargs="+", default=None, help="seeds and ranges, e.g. 0-19 (default: 0-4)")
    for sweep in SWEEPS:  # one flag per robustness axis, e.g. --losses, --failure-fractions
        parser.add_argument(f"--{sweep.grid.replace('_', '-')}", nargs="+", type=float, default=None,
                            help=f"values to sweep of the {sweep.label} (default: 0)")
    parser.add_argument("--failure-time", type=float, default=None,
                        help="when the failing drones fail, s after the start (default: half-way through)")
    parser.add_argument("--backends", nargs="+", default=None,
                        help="pointmass and/or mujoco (default: pointmass)")
    parser.add_argument("--seconds", dest="episode_seconds", type=float, default=None,
                        help="episode length in s (default: each task's own)")
    parser.add_argument("--out", default=None, help=f"output folder (default: {DEFAULTS['out']})")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes (default: all cores; 1: in this process)")
    parser.add_argument("--ray", action="store_true", default=None, help="run the cells as Ray tasks")
    parser.add_argument("--ray-address", default=None, help="Ray cluster address for ray.init (e.g. auto)")
    parser.add_argument("--video", nargs="+", default=None, metavar="FILTER",
                        help="mp4s for the cells matching each filter, e.g. policy=ppo,n=20,seed=0")
    parser.add_argument("--force", action="store_true", help="discard stored results and rerun every cell")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_config(path: str | Path) -> dict[str, Any]:
    """The options of a TOML file (top level, or its ``[bench]`` table).

    Raises:
        UserInputError: the file is not UTF-8 TOML or its ``bench`` is not a table (naming the file).
        FileNotFoundError: no such file (naming it).
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError as err:
            raise MissingDependencyError("reading --config needs Python >= 3.11 or the tomli package "
                                         "(pip install tomli)") from err
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise FileNotFoundError(f"configuration file {str(path)!r} not found") from None
    except UnicodeDecodeError:
        raise UserInputError(f"configuration file {str(path)!r} is not a text (UTF-8) TOML file") from None
    except tomllib.TOMLDecodeError as err:
        raise UserInputError(f"configuration file {str(path)!r} is not valid TOML: {err}") from None
    table = data.get("bench", data)
    if not isinstance(table, dict):
        raise UserInputError(f"configuration file {str(path)!r}: bench = {table!r} is invalid: give a [bench] "
                             "table of options")
    return dict(table)


def check_settings(settings: Mapping[str, Any], where: str = "") -> None:
    """``UserInputError`` naming the setting unless each run setting has its type (and every ``--video``
    filter its syntax)."""
    if not isinstance(settings["out"], (str, Path)) or not str(settings["out"]):
        raise UserInputError(f"{where}out = {settings['out']!r} is invalid: give a folder path")
    try:
        check_workers(settings["workers"])
    except UserInputError as err:
        raise UserInputError(f"{where}{err}") from None
    if not isinstance(settings["ray"], bool):
        raise UserInputError(f"{where}ray = {settings['ray']!r} is invalid: give true or false")
    if settings["ray_address"] is not None and not isinstance(settings["ray_address"], str):
        raise UserInputError(f"{where}ray_address = {settings['ray_address']!r} is invalid: give an address "
                             "string (e.g. 'auto')")
    video = settings["video"]
    if not isinstance(video, list) or not all(isinstance(spec, str) for spec in video):
        raise UserInputError(f"{where}video = {video!r} is invalid: give a filter string or a list of them, "
                             "e.g. ['policy=ppo,n=20,seed=0']")
    probe = Cell("idle", "aggregate", None, 2, 0, "pointmass")
    for spec in video:
        matches(probe, spec)  # raises on bad syntax


def resolve(args: argparse.Namespace) -> tuple[Grid, dict[str, Any]]:
    """The grid and the run settings from a TOML file (if given) overridden by the flags.

    Raises:
        UserInputError: any bad option, naming it (and the file, for options read from it).
    """
    values: dict[str, Any] = load_config(args.config) if args.config else {}
    grid_flags = ("policies", "tasks", "scenarios", "sizes", "seeds", "backends", *(s.grid for s in SWEEPS),
                  "episode_seconds", "failure_time")
    flagged = {name for name in (*grid_flags, *RUN_KEYS) if getattr(args, name, None) is not None}
    from_file = set(values) - flagged
    values.update({name: getattr(args, name) for name in flagged})
    settings = {name: values.pop(name, DEFAULTS[name]) for name in RUN_KEYS}
    if isinstance(settings["video"], str):
        settings["video"] = [settings["video"]]
    try:
        with user_input():
            check_settings(settings)
            return Grid.from_mapping(values), settings
    except UserInputError as err:  # name the file when the option at fault came from it
        text = str(err)
        if any(repr(name) in text or re.search(rf"(?<!\w){re.escape(name)}(?!\w)", text) for name in from_file):
            raise UserInputError(f"configuration file {str(args.config)!r}: {err}") from err
        raise


def command_line(grid: Grid, settings: Mapping[str, Any]) -> str:
    """The ``herdsim bench`` command that reproduces ``grid`` (for the leaderboard's header)."""
    parts = ["herdsim", "bench", "--policies", *grid.policies, "--tasks", *grid.tasks,
             "--scenarios", *(s or DEFAULT_SCENARIO for s in grid.scenarios),
             "--sizes", *map(str, grid.sizes), "--seeds", *_seed_ranges(grid.seeds),
             "--backends", *grid.backends]
    for sweep in SWEEPS:
        values = getattr(grid, sweep.grid)
        if values != (0.0,):
            parts += [f"--{sweep.grid.replace('_', '-')}", *(f"{v:g}" for v in values)]
    if grid.options.episode_seconds is not None:
        parts += ["--seconds", f"{grid.options.episode_seconds:g}"]
    if grid.options.failure_time is not None:
        parts += ["--failure-time", f"{grid.options.failure_time:g}"]
    parts += ["--out", str(settings["out"])]
    return " ".join(shlex.quote(p) for p in parts)


def _seed_ranges(seeds: Sequence[int]) -> list[str]:
    """Consecutive seeds folded into ``a-b`` ranges."""
    out: list[str] = []
    for seed in seeds:
        if out and "-" in out[-1] and int(out[-1].split("-")[1]) == seed - 1:
            out[-1] = f"{out[-1].split('-')[0]}-{seed}"
        elif out and out[-1].isdigit() and int(out[-1]) == seed - 1:
            out[-1] = f"{out[-1]}-{seed}"
        else:
            out.append(str(seed))
    return out


FILTER_FIELDS = ("policy", "task", "scenario", "n", "seed", "backend", *SWEEP_NAMES)
"""Fields of a ``--video`` filter."""


def matches(cell: Cell, spec: str) -> bool:
    """Whether ``cell`` matches a ``field=value,...`` filter (fields: :data:`FILTER_FIELDS`)."""
    wanted = {}
    for part in filter(None, spec.split(",")):
        name, sep, value = part.partition("=")
        ok = bool(sep) and name in FILTER_FIELDS
        if ok and name in SWEEP_NAMES:
            try:
                value = f"{float(value):g}"
            except ValueError:
                ok = False
        if not ok:
            raise UserInputError(f"video filter {spec!r} is invalid: write field=value pairs joined by commas, "
                             f"fields {', '.join(FILTER_FIELDS)} (e.g. policy=ppo,n=20,seed=0)")
        wanted[name] = value
    actual = {"policy": cell.policy, "task": cell.task, "scenario": cell.scenario or DEFAULT_SCENARIO,
              "n": str(cell.n), "seed": str(cell.seed), "backend": cell.backend,
              **{name: f"{getattr(cell, name):g}" for name in SWEEP_NAMES}}
    return all(actual[k] == v for k, v in wanted.items())


def video_name(cell: Cell) -> str:
    """A file name for a cell's video (its key with unsafe characters replaced)."""
    return re.sub(r"[^A-Za-z0-9=._-]+", "_", cell.key).strip("_") + ".mp4"


def run(args: argparse.Namespace) -> int:
    grid, settings = resolve(args)  # everything checked before a file is made
    out = ensure_writable_dir(settings["out"])
    command = command_line(grid, settings)
    try:
        with stop_on_sigterm():
            report = run_grid(grid, out, workers=settings["workers"], ray=settings["ray"],
                              ray_address=settings["ray_address"], force=args.force,
                              progress=not args.no_progress, meta={"command": command})
    except BenchInterrupted as stop:
        print(f"herdsim bench: interrupted, {stop.kept} cells kept, rerun to resume", file=sys.stderr)
        return 128 + stop.signum
    log.info("ran %d cells, %d already done", len(report.ran), len(report.skipped))
    board = leaderboard(report.rows, grid)
    table = leaderboard_markdown(board)
    write_text(out / "leaderboard.md", f"Made by `{command}`\n\n{table}")
    write_json(out / "leaderboard.json", {"command": command, "grid": grid.describe(), "entries": board})
    if not args.no_plots:
        for path in draw(board, out):
            log.info("wrote %s", path)
    for spec in settings["video"]:
        for cell in (c for c in grid.cells() if matches(c, spec)):
            path = ensure_writable_dir(out / "videos") / video_name(cell)
            if not path.exists():
                run_cell(cell, grid.options, video=path)
                log.info("wrote %s", path)
    print(table)
    return 0


# ------------------------------------------------------------------------------------------------
# plots


def draw(board: Sequence[Mapping[str, Any]], out: Path) -> list[str]:
    """Metric-vs-size figures (per task, backend, scenario and robustness values), degradation curves
    against each robustness axis the grid sweeps (per task, backend, scenario, n and the other axes'
    values), and the fragmentation rates."""
    from herdsim.scripts.figures import save

    written = []
    place = ("task", "backend", "scenario")
    for key, entries in _split(board, (*place, *SWEEP_NAMES)).items():
        (task, backend, scenario), values = key[:3], dict(zip(SWEEP_NAMES, key[3:], strict=True))
        fig = sweep_figure(entries, "n", SIZE_METRICS, f"{task}, {backend}, scenario {scenario}{_title(values)}",
                           "swarm size n")
        written.append(save(fig, out / f"size_{task}_{backend}_{scenario}{_suffix(values)}.png"))
    for sweep in SWEEPS:
        others = tuple(name for name in SWEEP_NAMES if name != sweep.name)
        for key, entries in _split(board, (*place, "n", *others)).items():
            if len({e[sweep.name] for e in entries}) < 2:
                continue
            (task, backend, scenario, n), values = key[:4], dict(zip(others, key[4:], strict=True))
            fig = sweep_figure(entries, sweep.name, DEGRADATION_METRICS,
                               f"degradation: {task}, {backend}, scenario {scenario}, n = {n}{_title(values)}",
                               sweep.label)
            axis = "" if sweep.name == "loss" else f"{sweep.name}_"  # the loss plots' names predate the others
            written.append(save(fig, out / f"degradation_{axis}{task}_{backend}_{scenario}_n{n}{_suffix(values)}.png"))
    written.append(save(fragmentation_figure(board), out / "fragmentation.png"))
    return written


def _title(values: Mapping[str, float]) -> str:
    """``', loss 0.2, noise 0.1'`` for the robustness values that are not 0."""
    return "".join(f", {name} {value:g}" for name, value in values.items() if value)


def _suffix(values: Mapping[str, float]) -> str:
    """``'_loss0.2_noise0.1'`` for the robustness values that are not 0 (file names)."""
    return "".join(f"_{name}{value:g}" for name, value in values.items() if value)


def _split(entries: Sequence[Mapping[str, Any]], fields: Sequence[str]) -> dict[tuple, list]:
    groups: dict[tuple, list] = {}
    for e in entries:
        groups.setdefault(tuple(e[f] for f in fields), []).append(e)
    return groups


POLICY_COLOURS = {"ppo": "tab:blue", "idle": "tab:gray", "random": "tab:olive"}
SPARE_COLOURS = ("tab:green", "tab:brown", "tab:cyan", "black", "tab:pink")


def _colour(policy: str, index: int) -> str:
    """The scripted laws' colours of the paper figures; fixed ones for the others."""
    from herdsim.scripts.figures import METHOD_COLOURS

    known = {**METHOD_COLOURS, **POLICY_COLOURS}
    return known.get(policy, SPARE_COLOURS[index % len(SPARE_COLOURS)])


def sweep_figure(entries: Sequence[Mapping[str, Any]], x: str, panels: Mapping[str, str], title: str,
                 xlabel: str):
    """One panel per metric of ``panels`` against the entry field ``x``, one line per policy (error bars:
    95 % intervals)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.8), layout="constrained")
    for k, (policy, rows) in enumerate(_split(entries, ("policy",)).items()):
        rows = sorted(rows, key=lambda e: e[x])
        xs = np.array([e[x] for e in rows])
        for ax, name in zip(axes, panels, strict=True):
            mean = np.array([e[name] for e in rows], dtype=float)
            half = None if name in RATE_FIELDS else np.nan_to_num([e[f"{name}_ci"] for e in rows])
            ax.errorbar(xs, mean, yerr=half, marker="o", ms=3, lw=1, capsize=2, color=_colour(policy[0], k),
                        label=policy[0])
    for ax, (name, label) in zip(axes, panels.items(), strict=True):
        ax.set_xlabel(xlabel, fontsize=7)
        ax.set_ylabel(label, fontsize=7)
        ax.tick_params(labelsize=6)
        if name in RATE_FIELDS:
            ax.set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=6)
    fig.suptitle(title, fontsize=8)
    return fig


def fragmentation_figure(board: Sequence[Mapping[str, Any]]):
    """Fraction of seeds ending in more than one component, per policy and swarm size (all tasks)."""
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(e["policy"] for e in board))
    sizes = sorted({e["n"] for e in board})
    rate = {}
    for (policy, n), rows in _split(board, ("policy", "n")).items():
        seeds = sum(e["seeds"] for e in rows)
        rate[policy, n] = sum(e["fragmented_count"] for e in rows) / seeds if seeds else math.nan
    width_in = max(3.2, 0.45 * len(sizes) * len(policies) + 2.0)
    fig, ax = plt.subplots(figsize=(width_in, 2.6), layout="constrained")
    width = 0.8 / len(policies)
    x = np.arange(len(sizes))
    for k, policy in enumerate(policies):
        ax.bar(x + (k - (len(policies) - 1) / 2) * width, [rate.get((policy, n), math.nan) for n in sizes],
               width, color=_colour(policy, k), label=policy)
    ax.set_xticks(x, [str(n) for n in sizes], fontsize=6)
    ax.set_xlabel("swarm size n", fontsize=7)
    ax.set_ylabel("fragmentation rate", fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6)
    return fig
