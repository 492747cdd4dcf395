"""``herdsim perf``: speed benchmarks printed as Markdown tables (never asserted in tests)."""

from __future__ import annotations

import argparse
import importlib

TARGETS = {
    "pointmass": "herdsim.scripts.perf_pointmass",
    "flight": "herdsim.scripts.perf_flight",
    "env": "herdsim.scripts.perf_env",
    "scene": "herdsim.scripts.perf_scene",
    "torchrl": "herdsim.scripts.perf_torchrl",
}
ON_REQUEST = {"compare": "herdsim.scripts.perf_compare"}
"""Benchmarks that ``all`` leaves out (``compare`` needs a ``--base`` revision)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", choices=[*TARGETS, *ON_REQUEST, "all"], help="what to benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="options passed to the benchmark")


def run(args: argparse.Namespace) -> int:
    targets = list(TARGETS) if args.target == "all" else [args.target]
    for name in targets:
        print(f"\n## herdsim perf {name}\n")
        importlib.import_module({**TARGETS, **ON_REQUEST}[name]).main(args.rest)
    return 0
