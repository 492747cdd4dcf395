"""Soak benchmark: a long flight of the MuJoCo swarm, checked for leaks, warnings and drifting metrics.

    python -m herdsim.scripts.soak                     # one simulated hour, 50 drones (about 5 min)
    python -m herdsim.scripts.soak --seconds 120 --window 30 --wind 2

The aggregate flight (the swarm law runs from t = 0) is stepped for ``--seconds`` without keeping a
trajectory; every ``--window`` simulated seconds a table row gives the window's worst values (components,
collisions, crashes, altitude error, nearest pair) and the metrics at its end, with the process's resident
memory. Passing means: memory at the end within 5 % of memory after the first window, no warning of any kind
(Python ``warnings``, log records at WARNING or above, MuJoCo's warning counters), one component, no collision
or crash, altitude within 0.1 m, and the last window's M1 within 0.05 m and M2 within 10 % of the first window's
(the swarm settles in the first window: make it long enough). Exits 0 when
it passes, 1 otherwise. Not part of the test suite's default run (``tests/test_soak.py`` is marked slow).
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import os
import sys
import time
import warnings
from collections.abc import Sequence

import numpy as np

RSS_TOLERANCE = 0.05
"""Allowed relative growth of resident memory from the end of the first window to the end of the run."""
M1_TOLERANCE = 0.05
"""Allowed change of M1 (m) from the first window's end to the last window's end (M1 is a small spread)."""
M2_TOLERANCE = 0.10
"""Allowed relative change of M2 from the first window's end to the last window's end."""
ALTITUDE_TOLERANCE = 0.1
"""Largest allowed altitude error of any drone after the first window, m."""


def rss_mb() -> float:
    """Resident set size of this process in MiB (Linux ``/proc``; elsewhere the peak from ``getrusage``)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class _CountWarnings(logging.Handler):
    """Counts log records at WARNING and above (MuJoCo's warnings arrive through absl logging)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(f"{record.name}: {record.getMessage()}")


def soak_config(n: int, seconds: float, window: float, wind: float, seed: int, sample_every: float = 1.0):
    """The soak's ``MissionConfig``, after checking every option (``ValueError`` naming the one at fault)."""
    from herdsim.controllers.base import check_range
    from herdsim.envs.flight import MissionConfig
    from herdsim.envs.physics.disturbances import WindConfig

    check_range("soak", "window", window, 0.0, low_open=True)
    check_range("soak", "sample_every", sample_every, 0.0, low_open=True)
    check_range("soak", "wind", wind, 0.0)
    wind_config = None if wind == 0.0 else WindConfig(mean=(wind, 0.0, 0.0), gust_sigma=(0.5, 0.5, 0.25))
    return MissionConfig(n_drones=n, flight="aggregate", seconds=seconds, seed=seed, wind=wind_config)


def soak(n: int = 50, seconds: float = 3600.0, window: float = 600.0, wind: float = 0.0, seed: int = 0,
         sample_every: float = 1.0) -> tuple[list[dict], dict]:
    """Fly the aggregate flight for ``seconds``; returns the per-window rows and the verdict.

    Args:
        n: number of drones.
        seconds: simulated time, s.
        window: table row period, s.
        wind: constant wind speed along +x, m/s (0: still air); with wind, 0.5 m/s gusts (τ = 2 s).
        seed: start positions (and gusts).
        sample_every: metrics sampling period within a window, s.
    """
    from herdsim.envs.flight import FlightMission

    config = soak_config(n, seconds, window, wind, seed, sample_every)
    mission = FlightMission(config)
    dt = mission.swarm.control_dt
    steps_per_window, steps_per_sample = max(1, round(window / dt)), max(1, round(sample_every / dt))
    total = round(seconds / dt)
    handler = _CountWarnings()
    logging.getLogger().addHandler(handler)
    rows: list[dict] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mission.reset()
            worst = _fresh_window()
            start = window_start = time.perf_counter()
            for k in range(1, total + 1):
                mission.step()
                worst["collisions"] += len(mission.collisions())
                if k % steps_per_sample == 0 or k % steps_per_window == 0 or k == total:
                    row = mission.record()
                    z = mission.swarm.positions()[:, 2]
                    worst["components"] = max(worst["components"], int(row["components"]))
                    worst["crashed"] = max(worst["crashed"], int(row["crashed"]))
                    worst["altitude_error"] = max(worst["altitude_error"], float(np.abs(z - config.altitude).max()))
                    worst["min_distance"] = min(worst["min_distance"], float(row["min_distance_3d"]))
                if k % steps_per_window == 0 or k == total:
                    gc.collect()
                    now = time.perf_counter()
                    rows.append({
                        "t_end": k * dt, "wall_s": now - window_start,
                        "rtf": (k * dt - (rows[-1]["t_end"] if rows else 0.0)) / (now - window_start),
                        "rss_mb": rss_mb(), **worst, "m1": float(row["m1"]), "m2": float(row["m2"]),
                        "negotiation_error": float(row["negotiation_pos_error"]),
                        "mujoco_warnings": int(mission.swarm.data.warning.number.sum()),
                    })
                    worst, window_start = _fresh_window(), now
            elapsed = time.perf_counter() - start
    finally:
        logging.getLogger().removeHandler(handler)
    warning_texts = [f"{w.category.__name__}: {w.message}" for w in caught] + handler.records
    return rows, _verdict(rows, warning_texts, elapsed)


def _fresh_window() -> dict:
    return {"components": 0, "collisions": 0, "crashed": 0, "altitude_error": 0.0, "min_distance": math.inf}


def _verdict(rows: list[dict], warning_texts: list[str], elapsed: float) -> dict:
    first, last = rows[0], rows[-1]
    later = rows[1:] or rows
    growth = (last["rss_mb"] - first["rss_mb"]) / first["rss_mb"]
    drift = {"m1": abs(last["m1"] - first["m1"]), "m2": abs(last["m2"] - first["m2"]) / first["m2"]}
    checks = {
        f"RSS growth {100 * growth:+.2f} % (≤ {100 * RSS_TOLERANCE:g} %)": growth <= RSS_TOLERANCE,
        f"warnings: {len(warning_texts)} Python/log, {last['mujoco_warnings']} MuJoCo":
            not warning_texts and last["mujoco_warnings"] == 0,
        f"components max {max(r['components'] for r in rows)} (= 1)": all(r["components"] == 1 for r in rows),
        f"collisions {sum(r['collisions'] for r in rows)}, crashed {max(r['crashed'] for r in rows)}":
            all(r["collisions"] == 0 and r["crashed"] == 0 for r in rows),
        f"altitude error after the first window {max(r['altitude_error'] for r in later):.3f} m "
        f"(≤ {ALTITUDE_TOLERANCE:g} m)": all(r["altitude_error"] <= ALTITUDE_TOLERANCE for r in later),
        f"M1 change {drift['m1']:.3f} m (≤ {M1_TOLERANCE:g} m), M2 change {100 * drift['m2']:.1f} % "
        f"(≤ {100 * M2_TOLERANCE:g} %)": drift["m1"] <= M1_TOLERANCE and drift["m2"] <= M2_TOLERANCE,
    }
    return {"passed": all(checks.values()), "checks": checks, "warnings": warning_texts[:10],
            "rss_growth": growth, "metric_drift": drift, "wall_s": elapsed}


def format_table(rows: list[dict], verdict: dict) -> str:
    """The Markdown table of the windows and the verdict lines."""
    lines = ["| window end (s) | wall (s) | real-time factor | RSS (MiB) | components max | collisions | crashed "
             "| altitude error max (m) | min distance (m) | M1 (m) | M2 (m) | negotiation error (m) |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['t_end']:.0f} | {r['wall_s']:.1f} | {r['rtf']:.1f} | {r['rss_mb']:.1f} | {r['components']} "
                     f"| {r['collisions']} | {r['crashed']} | {r['altitude_error']:.3f} | {r['min_distance']:.2f} "
                     f"| {r['m1']:.3f} | {r['m2']:.2f} | {r['negotiation_error']:.1e} |")
    lines.append("")
    lines += [f"- {'pass' if ok else 'FAIL'}: {text}" for text, ok in verdict["checks"].items()]
    lines += [f"  - {text}" for text in verdict["warnings"]]
    lines.append(f"- wall time {verdict['wall_s']:.0f} s; verdict: {'PASS' if verdict['passed'] else 'FAIL'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="herdsim-soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--drones", type=int, default=50, help="number of quadrotors (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=3600.0, help="simulated time in s (default: %(default)s)")
    parser.add_argument("--window", type=float, default=600.0, help="table row period in s (default: %(default)s)")
    parser.add_argument("--wind", type=float, default=0.0, help="wind along +x in m/s, with gusts (default: none)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:  # the options are checked before the flight starts; a ValueError of the flight itself is a bug
        soak_config(args.drones, args.seconds, args.window, args.wind, args.seed)
    except ValueError as err:
        print(f"herdsim-soak: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    rows, verdict = soak(args.drones, args.seconds, args.window, args.wind, args.seed)
    print(f"soak: {args.drones} drones, aggregate flight, {args.seconds:g} s simulated"
          + (f", wind {args.wind:g} m/s with gusts" if args.wind else "") + "\n")
    print(format_table(rows, verdict))
    return 0 if verdict["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
