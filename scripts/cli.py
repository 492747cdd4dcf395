"""The ``herdsim`` command line: one sub-command per job.

    herdsim fly      a MuJoCo quadrotor swarm flight with metrics, plots and video (the main job)
    herdsim repro    the paper's numerical study (Figs. 3 and 4) on point-mass robots
    herdsim bench    policies x tasks x scenarios x sizes x seeds x backends, resumable, with a leaderboard
    herdsim train    the learned baselines (parameter-shared PPO; bc: imitation of the shepherding scheme)
    herdsim perf     benchmarks that print tables (pointmass, flight, env)
    herdsim list     registered scenarios, controllers and tasks

Errors in what the user asked for (bad option values or files, unwritable paths, a missing optional
dependency or renderer) end the program with a one-line message and exit status 2, never a traceback:
each sub-command validates its options at its boundary and raises :class:`UserError`
(:class:`herdsim.envs.io.UserInputError`). Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
from collections.abc import Iterator, Sequence
from typing import NoReturn

from herdsim.envs.io import MissingDependencyError, UserInputError

# sub-command → module with ``add_arguments(parser)`` and ``run(args) -> int``
COMMANDS = {
    "fly": ("herdsim.scripts.fly", "fly a MuJoCo quadrotor swarm (the paper's flight study, Fig. 5)"),
    "repro": ("herdsim.scripts.repro", "reproduce the paper's numerical study (Figs. 3-4) on point masses"),
    "bench": ("herdsim.scripts.bench.cli", "compare policies on a grid of tasks, sizes, seeds and backends"),
    "train": ("herdsim.scripts.train", "train a learned baseline on the aggregate task (--algorithm ppo, bc)"),
    "perf": ("herdsim.scripts.perf", "speed benchmarks, printed as Markdown tables"),
    "list": ("herdsim.scripts.listing", "list registered scenarios, controllers and tasks"),
}


UserError = UserInputError
"""A problem with what the user asked for: reported in one line, exit status 2 (a ``ValueError``)."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (no usage block), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="herdsim", description=__doc__.split("\n\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(p)
        p.set_defaults(_module=module)
    return parser


@contextlib.contextmanager
def command_logging(verbose: bool) -> Iterator[None]:
    """For the command's duration, herdsim's own messages to stderr, INFO and up (DEBUG with ``-v``).

    Set on the ``herdsim`` logger, not the root: a library imported by a sub-command may already have given
    the root logger a handler, which would make ``logging.basicConfig`` do nothing and hide every message.
    The logger is restored afterwards (``main`` may run more than once in one process, as in the tests)."""
    logger = logging.getLogger("herdsim")
    saved = logger.level, logger.propagate
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    logger.setLevel(logging.DEBUG if verbose else logging.INFO)
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of each message (main() may run more than once in
    one process, each time with another stderr)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help (0), or a usage error already reported in one line (2)
        return int(stop.code or 0)
    try:
        with command_logging(args.verbose):
            return int(importlib.import_module(args._module).run(args) or 0)
    except (UserInputError, MissingDependencyError, OSError) as err:
        if args.verbose:
            raise
        print(f"herdsim {args.command}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # a diverging simulation or no working renderer: why, in one line
        from herdsim.envs.physics.quadrotor import SimulationUnstable
        from herdsim.envs.render.rendering import RenderingUnavailableError

        if args.verbose or not isinstance(err, (SimulationUnstable, RenderingUnavailableError)):
            raise
        print(f"herdsim {args.command}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 1 if isinstance(err, SimulationUnstable) else 2
    except KeyboardInterrupt:
        print(f"herdsim {args.command}: interrupted; results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
