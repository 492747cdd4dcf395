"""``herdsim list``: the registered scenarios and controllers."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", nargs="?", choices=("scenarios", "controllers", "tasks", "all"), default="all")


def run(args: argparse.Namespace) -> int:
    from herdsim.controllers.registry import CONTROLLERS
    from herdsim.envs.benchmark.scenarios import SCENARIOS

    if args.what in ("scenarios", "all"):
        print("scenarios:")
        for name, factory in SCENARIOS.items():
            doc = (factory.__doc__ or "").strip().splitlines()
            print(f"  {name:12s} {doc[0] if doc else ''}")
    if args.what in ("controllers", "all"):
        print("controllers:")
        for name, entry in CONTROLLERS.items():
            print(f"  {name:12s} {entry.label}: {entry.description}")
    if args.what in ("tasks", "all"):
        from herdsim.envs.benchmark.tasks import TASKS

        print("tasks (herdsim.envs.parallel_env(task=...)):")
        for name, task in TASKS.items():
            print(f"  {name:12s} {task.description}")
    return 0
