"""``herdsim repro``: the paper's numerical study (§5.2, Figs. 3 and 4) on point-mass robots.

Runs the three methods (shepherding, Olfati-Saber Alg. 1, the reconstructed earlier law [11]) on the
four reconstructed Fig. 3 cases and the shepherding scheme on the Fig. 4 tracking case. Each run is
written as soon as it finishes (``runs/<case>__<method>.npz``) together with the updated metrics table
(``metrics.json``, ``metrics.md``); rerunning the command skips finished runs, so an interrupted
reproduction resumes. Each run stores the options that made it (case, method, seed, duration, dt); a
resume reuses only runs made with the same options and refuses, before running anything, a folder whose
runs were made with others (or cannot be read), saying which file and how to go on. Figures are drawn
from the saved runs at the end. ``--layout FILE`` runs the methods from your start positions instead of the
four cases (``herdsim.envs.benchmark.layouts.load_positions``; the same path as ``SwarmEnvConfig.positions``).

Every run goes through the one swarm core (:func:`herdsim.envs.study.simulate`).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import math
import time
import zipfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from herdsim.controllers.registry import CONTROLLERS, make_controller
from herdsim.envs.benchmark import metrics
from herdsim.envs.benchmark.layouts import load_positions
from herdsim.envs.benchmark.scenarios import Scenario, from_positions, make_scenario
from herdsim.envs.io import UserInputError, ensure_writable_dir, write_json, write_text
from herdsim.envs.study import Trajectory, simulate

log = logging.getLogger(__name__)

CASES = ("case1", "case2", "case3", "case4")
METHODS = ("shepherding", "olfati", "earlier_law")
TRACK_RUNS = (("track", "shepherding"),)

LAYOUT_CASE = "layout"
"""Name of the case started from ``--layout FILE``."""

MAX_STEPS = 10_000_000
"""Most control steps one run may take (duration / dt)."""

# columns of the metrics table: key in the summary row → header
COLUMNS = {
    "case": "case", "method": "method", "n": "n", "m1": "M1 [m]", "m2": "M2 [m]", "m3": "M3",
    "components": "components", "min_distance": "min dist [m]", "void": "void", "mean_nn": "mean nn [m]",
    "herding_fraction": "herding", "negotiation_pos_error": "neg. err p [m]", "settle_time": "settle [s]",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results/repro", help="output folder (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=None, help="override every run's duration")
    parser.add_argument("--dt", type=float, default=0.01, help="control step in s (default: %(default)s)")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES, help="Fig. 3 cases to run")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS, help="methods to run")
    parser.add_argument("--no-track", action="store_true", help="skip the Fig. 4 tracking run")
    parser.add_argument("--no-figures", action="store_true", help="skip drawing the figures")
    parser.add_argument("--force", action="store_true", help="rerun runs whose results already exist")
    parser.add_argument("--layout", default=None, metavar="FILE",
                        help="start the Fig. 3 runs from your layout instead of cases 1-4 (.npy or .csv, n x 2 or "
                             "n x 3, metres; a connected start at r_s): one case named 'layout'")


def planned_runs(args: argparse.Namespace) -> list[tuple[str, str]]:
    cases = [LAYOUT_CASE] if getattr(args, "layout", None) else args.cases
    runs = [(case, method) for case in cases for method in args.methods]
    return runs if args.no_track else runs + list(TRACK_RUNS)


def summarise(case: str, method: str, traj: Trajectory, wall: float) -> dict:
    """One row of the metrics table: final metrics plus the settle time of M2 (5 % band)."""
    final = traj.final_metrics()
    row = {"case": case, "method": method, "label": CONTROLLERS[method].label, "n": traj.positions.shape[1]}
    row.update({k: final.get(k, float("nan")) for k in COLUMNS if k not in row})
    row["settle_time"] = float(metrics.settle_time(traj.times, traj.metrics["m2"], 0.05))
    row["wall_s"] = wall
    return row


def markdown_table(rows: list[dict]) -> str:
    def fmt(v: object) -> str:
        if isinstance(v, float):
            return "—" if not np.isfinite(v) else (f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}")
        return str(v)

    head = "| " + " | ".join(COLUMNS.values()) + " |"
    rule = "|" + "---|" * len(COLUMNS)
    body = ["| " + " | ".join(fmt(r["label"] if k == "method" else r[k]) for k in COLUMNS) + " |" for r in rows]
    return "\n".join([head, rule, *body]) + "\n"


def check_args(args: argparse.Namespace) -> None:
    """``UserInputError`` naming the flag unless ``--seed``, ``--seconds`` and ``--dt`` are usable."""
    if args.seed < 0:
        raise UserInputError(f"--seed {args.seed} is invalid: give a whole number >= 0")
    if not (math.isfinite(args.dt) and 0.0 < args.dt <= 1.0):
        raise UserInputError(f"--dt {args.dt:g} is invalid: give a control step in s in (0, 1], e.g. 0.01")
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0.0):
        raise UserInputError(f"--seconds {args.seconds:g} is invalid: give a duration in s > 0")


def user_layout(path: str) -> Scenario:
    """The scenario of ``--layout FILE``: its start positions at rest, free swarming for 100 s (the Fig. 3
    cases' horizon); ``UserInputError`` on one line for a file that cannot be used."""
    try:
        positions = load_positions(path)
        return from_positions(positions[:, :2], name=LAYOUT_CASE, description=f"user layout {path}")
    except (OSError, ValueError) as err:
        raise UserInputError(f"--layout {path!r}: {' '.join(str(err).split())}") from None


def run_options(case: str, method: str, duration: float, args: argparse.Namespace, scenario=None) -> dict:
    """What makes a run: the options stored with it and compared on a resume (the flags, the law's
    parameters, and a digest of the start layout, so a changed default or layout generator shows too)."""
    options = {"case": case, "method": method, "seed": int(args.seed), "seconds": float(duration),
               "dt": float(args.dt)}
    params = getattr(make_controller(method), "params", None)
    if dataclasses.is_dataclass(params):
        options["controller"] = json.loads(json.dumps(dataclasses.asdict(params), default=repr))
    if scenario is not None:
        digest = hashlib.sha256(np.ascontiguousarray(scenario.positions, dtype=float).tobytes())
        options["start"] = digest.hexdigest()[:16]
    return options


def load_run(path: Path) -> Trajectory:
    """A saved run; ``UserInputError`` naming the file if it cannot be read."""
    try:
        return Trajectory.load(path)
    except (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
        if path.stat().st_size == 0:
            kind = "empty"
        elif isinstance(err, (zipfile.BadZipFile, EOFError)):
            kind = "truncated or not an .npz archive"
        else:
            kind = "not a run saved by herdsim repro"
        raise UserInputError(f"{str(path)!r} is {kind}: delete it to rerun that run, or pass --force to rerun "
                             "every run") from None


FLAG_OPTIONS = ("seed", "seconds", "dt")


def _format_options(options: object, other: dict) -> str:
    """The flags of ``options``, and which of its other parts differ from ``other``."""
    if not isinstance(options, dict):
        return "unrecorded options (an older herdsim)"
    text = ", ".join(f"{k}={options[k]:g}" if isinstance(options[k], float) else f"{k}={options[k]}"
                     for k in FLAG_OPTIONS if k in options)
    names = {"controller": "other controller parameters", "start": "another start layout"}
    differ = [names.get(k, k) for k in sorted(set(options) | set(other)) if k not in FLAG_OPTIONS
              and options.get(k) != other.get(k)]
    return text + "".join(f", {d}" for d in differ)


def run(args: argparse.Namespace) -> int:
    check_args(args)
    plan = []
    layout = user_layout(args.layout) if getattr(args, "layout", None) else None
    for case, method in planned_runs(args):
        scenario = layout if case == LAYOUT_CASE else make_scenario(case, seed=args.seed)
        duration = scenario.duration if args.seconds is None else args.seconds
        if round(duration / args.dt) > MAX_STEPS:
            raise UserInputError(f"{case}: {duration:g} s at --dt {args.dt:g} is {round(duration / args.dt)} steps, "
                                 f"more than {MAX_STEPS}: give a larger --dt or a shorter --seconds")
        plan.append((case, method, scenario, duration, run_options(case, method, duration, args, scenario)))
    out = ensure_writable_dir(args.out)
    runs_dir = ensure_writable_dir(out / "runs")
    stored: dict[tuple[str, str], Trajectory] = {}
    for case, method, _, _, options in plan:  # every stored run checked before anything runs
        path = runs_dir / f"{case}__{method}.npz"
        if not path.exists() or args.force:
            continue
        traj = load_run(path)
        made = traj.info.get("options")
        if made != options:
            raise UserInputError(f"{str(path)!r} was made with {_format_options(made, options)}, not "
                                 f"{_format_options(options, options)}: "
                                 "choose another --out, pass the same options, or pass --force to rerun every run")
        stored[case, method] = traj
    rows: list[dict] = []
    for case, method, scenario, duration, options in plan:
        path = runs_dir / f"{case}__{method}.npz"
        if (case, method) in stored:
            traj = stored[case, method]
            log.info("%-6s %-12s already done (%s)", case, method, path)
            wall = traj.info.get("wall_s", float("nan"))
        else:
            controller = make_controller(method)
            steps = round(duration / args.dt)
            with tqdm(total=steps, desc=f"{case} {method}", unit="step", leave=False) as bar:
                start = time.perf_counter()
                traj = simulate(scenario, controller, duration=duration, dt=args.dt,
                                progress=lambda k, total: bar.update(1))
                wall = time.perf_counter() - start
            traj.info.update(seed=args.seed, wall_s=wall, description=scenario.description, options=options)
            traj.save(path)
        rows.append(summarise(case, method, traj, wall))
        r = rows[-1]
        log.info("%-6s %-20s n=%-4d components=%d M1=%.3f M2=%.2f void=%.2f (%.1f s)", case, r["label"], r["n"],
                 r["components"], r["m1"], r["m2"], r["void"], wall)
        write_json(out / "metrics.json", {"seed": args.seed, "dt": args.dt, "seconds": args.seconds,
                                          "runs": rows})
        write_text(out / "metrics.md", markdown_table(rows))
    if not args.no_figures:
        from herdsim.scripts import figures

        for name in figures.draw_repro(out, rows, load_runs(out, rows)):
            log.info("wrote %s", name)
    print(markdown_table(rows))
    return 0


def load_runs(out: Path, rows: list[dict]) -> dict[tuple[str, str], Trajectory]:
    """The saved trajectories of ``rows``, keyed by (case, method)."""
    return {(r["case"], r["method"]): load_run(out / "runs" / f"{r['case']}__{r['method']}.npz") for r in rows}
