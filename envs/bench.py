"""The benchmark harness: any policy, the same scenarios, seeds and metrics, one table.

A grid is policies × tasks × scenarios × swarm sizes × seeds × backends, times the robustness sweeps
(:data:`SWEEPS`: the radio's packet loss, delay and bandwidth, the sensing noise and blind sector, the
fraction of drones failing, and on MuJoCo the wind gusts and the vehicles' spread); each cell runs one
episode of the env core (:class:`~herdsim.envs.core.SingleWorldCore`) under one policy with the batched
policy call shape (scripted and learned alike) and yields one flat row: the swarm metrics at the episode's
end, the settle time, the tracking error, the collisions, the return and the wall time.

    grid = Grid(policies=("shepherding", "ppo"), sizes=(20,), seeds=tuple(range(20)))
    robust = Grid(policies=("shepherding",), losses=(0.0, 0.3), delays=(0.0, 0.1), noises=(0.0, 0.2),
                  failure_fractions=(0.0, 0.1))                                  # degradation curves
    report = run_grid(grid, "results/bench")              # resumable; processes on all cores
    board = leaderboard(report.rows, grid)                # means with 95 % t-intervals over seeds
    print(leaderboard_markdown(board))

Rows are appended to ``results.csv`` (flushed per row) as cells finish; ``results.json`` (the options,
the grid and the rows) is written atomically when the run starts and when it ends (``results.csv`` is
the record of every finished cell). Rerunning the same grid into the same folder skips the cells already
there, so a killed run loses at most the cells in flight. Results made under other episode options are
refused rather than mixed, a damaged result file is reported with its name and line, and a folder without
result rows counts as empty; a ``results.csv`` from before a sweep axis existed is upgraded in place (its
cells had the axis at 0, and keep their keys).

A grid holds at most :data:`MAX_CELLS` cells (checked before anything is expanded or written). Pool
workers ignore Ctrl-C (the parent stops them) and exit on their own when the parent process dies.

Policies by name (:func:`make_policy`): the scripted ``shepherding``, ``olfati``, ``earlier_law``,
``random`` (uniform in the action box), ``idle`` (zero acceleration: the do-nothing floor), the shipped
learned ``ppo``, and ``learned:<path>`` for any actor checkpoint of :mod:`herdsim.controllers.learned`.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import io
import itertools
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from herdsim.controllers.base import check_choice, check_range
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.policies import SCRIPTED_POLICIES, Policy, RandomPolicy, SwarmView, scripted_policy
from herdsim.controllers.sensing import SensingParams
from herdsim.envs import metrics
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.disturbances import VehicleRandomization, WindConfig
from herdsim.envs.faults import RandomFailures
from herdsim.envs.io import MissingDependencyError, UserInputError, ensure_writable_dir, write_json
from herdsim.envs.scenarios import SCENARIOS
from herdsim.envs.swarm_env import BACKENDS, SwarmEnvConfig
from herdsim.envs.tasks import TASKS

BASE_POLICIES = (*SCRIPTED_POLICIES, "random", "idle", "ppo")
"""Policy names :func:`make_policy` knows; ``learned:<path>`` loads any actor checkpoint."""

LEARNED_PREFIX = "learned:"

DEFAULT_SCENARIO = "default"
"""How a cell without a scenario (the task's default layout) is written in keys and tables."""



@dataclass(frozen=True)
class Sweep:
    """One robustness axis of a grid: the values in a :class:`Grid` field, one per :class:`Cell`."""

    name: str
    """The cell field, result column and key tag (``|name=value`` in keys where the value is not 0)."""
    grid: str
    """The :class:`Grid` field of the swept values (also the TOML name; the CLI flag with dashes)."""
    label: str
    """What the value is, with its unit (the x axis of the degradation plots)."""
    high: float | None
    """Values lie in [0, high) (None: [0, inf))."""
    mujoco_only: bool = False
    """The axis acts on the quadrotors' bodies (the point-mass backend has none)."""


SWEEPS = (
    Sweep("loss", "losses", "packet loss of the negotiation radio", 1.0),
    Sweep("delay", "delays", "delay of the negotiation radio [s]", None),
    Sweep("bandwidth", "bandwidths", "neighbours heard per sub-step (0: all)", None),
    Sweep("noise", "noises", "sensing noise σ [m, m/s]", None),
    Sweep("failure", "failure_fractions", "fraction of drones failing", 1.0),
    Sweep("blind", "blind_angles", "blind sector behind the drone [deg]", 360.0),
    Sweep("gust", "gusts", "wind gust σ [m/s] (MuJoCo)", None, mujoco_only=True),
    Sweep("spread", "spreads", "vehicle spread ± of mass, inertia, thrust, motor τ (MuJoCo)", 1.0, mujoco_only=True),
)
"""The robustness axes of a grid (see :meth:`Cell.config` for what each value sets), 0 meaning ideal."""

SWEEP_NAMES = tuple(s.name for s in SWEEPS)

KEY_FIELDS = ("policy", "task", "scenario", "n", "seed", "backend", *SWEEP_NAMES)
"""The fields that identify a cell."""

RESULT_FIELDS = (
    "return", "m1", "m2", "m3", "components", "void", "min_distance", "min_distance_episode", "collisions",
    "lost", "failed", "alive", "success", "fragmented", "settle_time", "tracking_error", "tracking_error_mean",
    "negotiation_pos_error", "steps", "sim_seconds", "wall_s",
)
"""Per-cell results, in column order (see :func:`run_cell` for their meaning)."""

ROW_FIELDS = ("key", *KEY_FIELDS, *RESULT_FIELDS)
"""Columns of ``results.csv``."""

LEGACY_DEFAULTS: dict[str, Any] = {"delay": 0.0, "bandwidth": 0.0, "noise": 0.0, "failure": 0.0, "blind": 0.0,
                                   "gust": 0.0, "spread": 0.0, "failed": 0}
"""Columns added after the first format, with the value every older row had (used to upgrade old files)."""

FORMAT = "herdsim-bench/2"

MAX_CELLS = 100_000
"""Most cells a grid may hold (a larger one is refused before its cells are expanded: split it into
several runs into the same folder, e.g. seed ranges one after the other)."""

HOLD_AFTER_ENV = "HERDSIM_BENCH_HOLD_AFTER"
"""Test hook: with this variable set to N, :func:`run_grid` stops (sleeps until killed) once it has
stored N new rows, so a test can kill it after a known row."""


# ------------------------------------------------------------------------------------------------
# the grid


@dataclass(frozen=True)
class EpisodeOptions:
    """Settings shared by every cell of a grid; results made under other options are not comparable."""

    episode_seconds: float | None = None
    """Episode length in s (None: each task's default, e.g. 30 s for aggregate)."""
    control_rate_hz: float = 50.0
    """Control steps per second (the rate the policies act at)."""
    sample_seconds: float = 0.5
    """Interval of the metric samples behind the settle time and the tracking error, s."""
    settle_tolerance: float = 0.05
    """Settle time: first time after which M2 stays within this fraction of its final value."""
    failure_time: float | None = None
    """When the failing drones of a ``failure_fractions`` sweep fail, s after the start (None: half-way
    through the episode)."""

    def __post_init__(self) -> None:
        owner = "EpisodeOptions"
        for f in fields(self):
            if isinstance(getattr(self, f.name), bool):
                raise ValueError(f"{owner}.{f.name} = {getattr(self, f.name)!r} is invalid: give a number, "
                                 "not a boolean")
        if self.episode_seconds is not None:
            check_range(owner, "episode_seconds", self.episode_seconds, 0.0, low_open=True)
        if self.failure_time is not None:
            check_range(owner, "failure_time", self.failure_time, 0.0)
        check_range(owner, "control_rate_hz", self.control_rate_hz, 0.0, 1000.0, low_open=True)
        check_range(owner, "sample_seconds", self.sample_seconds, 0.0, low_open=True)
        check_range(owner, "settle_tolerance", self.settle_tolerance, 0.0, 1.0, low_open=True)


@dataclass(frozen=True)
class Cell:
    """One episode of the grid: a policy on one task, layout, swarm size, seed and backend."""

    policy: str
    task: str
    scenario: str | None
    n: int
    seed: int
    backend: str
    loss: float = 0.0
    """Packet-loss probability of the drones' negotiation radio (0: ideal)."""
    delay: float = 0.0
    """Transmission delay of the negotiation radio, s (0: instantaneous)."""
    bandwidth: float = 0.0
    """At most this many neighbours (a whole number) heard per robot and negotiation sub-step, a random
    subset (0: all of them)."""
    noise: float = 0.0
    """Sensing noise σ on every measurement: neighbour offsets and own positions (m), relative and own
    velocities (m/s), swarm units (0: exact sensing). Observation-based policies see all of it; state-based
    ones (olfati, earlier_law) the drones' measured own states (``SingleWorldCore.view(measured=True)``)."""
    failure: float = 0.0
    """Fraction of the drones that fail (motors out) at ``EpisodeOptions.failure_time`` (0: none)."""
    blind: float = 0.0
    """Width of the blind sector centred behind each drone's heading, degrees: the field of view is
    360° − ``blind`` (0: all round)."""
    gust: float = 0.0
    """MuJoCo only: σ of the Ornstein–Uhlenbeck wind gusts on each horizontal axis, m/s, independent per
    drone with the default 2 s correlation time (0: calm air)."""
    spread: float = 0.0
    """MuJoCo only: domain randomisation, each drone's mass, inertia, rotor thrust constants and motor lag
    scaled by factors uniform in [1 − spread, 1 + spread] (0: every drone nominal)."""

    @property
    def key(self) -> str:
        """Stable identity, e.g. ``shepherding|aggregate|default|n=20|seed=3|pointmass``, with ``|loss=0.2``,
        ``|delay=0.1``, ``|bandwidth=2``, ``|noise=0.05``, ``|failure=0.1``, ``|blind=90``, ``|gust=1``,
        ``|spread=0.1`` added for each robustness value that is not 0."""
        scenario = self.scenario or DEFAULT_SCENARIO
        tags = "".join(f"|{name}={getattr(self, name):g}" for name in SWEEP_NAMES if getattr(self, name))
        return f"{self.policy}|{self.task}|{scenario}|n={self.n}|seed={self.seed}|{self.backend}{tags}"

    def config(self, options: EpisodeOptions, **overrides: Any) -> SwarmEnvConfig:
        """The environment configuration of this cell: a ``CommsParams(loss, delay, bandwidth)`` radio, sensing
        noise ``SensingParams`` with σ = ``noise`` on all four measurements, and ``RandomFailures(failure)`` at
        ``options.failure_time`` (half-way through the episode by default), a field of view of
        360° − ``blind``, a ``WindConfig`` with horizontal gusts of σ = ``gust`` and a ``VehicleRandomization``
        of ± ``spread``; ideal values set nothing."""
        bandwidth = int(self.bandwidth) if self.bandwidth else None
        comms = (CommsParams(loss=self.loss, delay=self.delay, bandwidth=bandwidth)
                 if self.loss or self.delay or bandwidth else None)
        sigma = self.noise
        sensing = SensingParams(position_noise=sigma, velocity_noise=sigma, self_position_noise=sigma,
                                self_velocity_noise=sigma, field_of_view=math.radians(360.0 - self.blind)
                                ) if sigma or self.blind else None
        config = SwarmEnvConfig(backend=self.backend, n_drones=self.n, task=self.task, scenario=self.scenario,
                                episode_seconds=options.episode_seconds, control_rate_hz=options.control_rate_hz,
                                comms=comms, sensing=sensing, **overrides)
        if self.gust:
            config = replace(config, wind=WindConfig(gust_sigma=(self.gust, self.gust, 0.0)))
        if self.spread:
            scale = (1.0 - self.spread, 1.0 + self.spread)
            config = replace(config, vehicles=VehicleRandomization(mass=scale, inertia=scale, thrust=scale,
                                                                   motor_time_constant=scale))
        if not self.failure:
            return config
        at = options.failure_time if options.failure_time is not None else 0.5 * config.episode_length
        return replace(config, failures=RandomFailures(self.failure, at))


@dataclass(frozen=True)
class Grid:
    """Policies × tasks × scenarios × sizes × seeds × backends × the robustness sweeps, plus the shared
    episode options."""

    policies: tuple[str, ...] = ("shepherding", "olfati", "earlier_law", "ppo")
    """Policy names (see :func:`make_policy`)."""
    tasks: tuple[str, ...] = ("aggregate",)
    """Keys of :data:`herdsim.envs.tasks.TASKS`."""
    scenarios: tuple[str | None, ...] = (None,)
    """Keys of :data:`herdsim.envs.scenarios.SCENARIOS`, or None for the task's default layout."""
    sizes: tuple[int, ...] = (20,)
    """Swarm sizes n."""
    seeds: tuple[int, ...] = tuple(range(5))
    """Episode seeds (the same seed gives every policy the same start)."""
    backends: tuple[str, ...] = ("pointmass",)
    """Physics backends."""
    losses: tuple[float, ...] = (0.0,)
    """Packet-loss probabilities of the negotiation radio to sweep (robustness: degradation curves)."""
    delays: tuple[float, ...] = (0.0,)
    """Delays of the negotiation radio to sweep, s."""
    bandwidths: tuple[float, ...] = (0.0,)
    """Neighbours heard per sub-step to sweep, whole numbers (0: all; see :attr:`Cell.bandwidth`)."""
    noises: tuple[float, ...] = (0.0,)
    """Sensing noise levels σ to sweep (see :attr:`Cell.noise`)."""
    failure_fractions: tuple[float, ...] = (0.0,)
    """Fractions of the drones failing to sweep, each in [0, 1) and leaving at least 2 of every size."""
    blind_angles: tuple[float, ...] = (0.0,)
    """Blind-sector widths to sweep, degrees in [0, 360) (see :attr:`Cell.blind`)."""
    gusts: tuple[float, ...] = (0.0,)
    """Wind gust levels σ to sweep, m/s (see :attr:`Cell.gust`; MuJoCo backend only)."""
    spreads: tuple[float, ...] = (0.0,)
    """Vehicle spreads to sweep, in [0, 1) (see :attr:`Cell.spread`; MuJoCo backend only)."""
    options: EpisodeOptions = field(default_factory=EpisodeOptions)
    """Settings shared by every cell."""

    def __post_init__(self) -> None:
        owner = "Grid"
        names = ("policies", "tasks", "scenarios", "sizes", "seeds", "backends", *(s.grid for s in SWEEPS))
        count = 1
        for name in names:  # the size first: a huge axis (seeds=range(10**9)) is refused before it is expanded
            value = getattr(self, name)
            if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
                raise ValueError(f"{owner}.{name} = {value!r} is invalid: give a sequence of values")
            size = len(value) if hasattr(value, "__len__") else None
            if size is not None:
                count *= max(size, 1)
                _check_cell_count(owner, count, name)
        for name in names:
            value = tuple(itertools.islice(getattr(self, name), MAX_CELLS + 1))
            if len(value) > MAX_CELLS:
                _check_cell_count(owner, len(value), name)
            for item in value:
                _check_entry_type(owner, name, item)
            value = tuple(dict.fromkeys(value))  # de-duplicated, order kept
            if not value:
                raise ValueError(f"{owner}.{name} is empty: give at least one value")
            object.__setattr__(self, name, value)
        _check_cell_count(owner, self.n_cells, "the grid")
        for policy in self.policies:
            try:
                check_policy_name(policy)
            except (ValueError, FileNotFoundError) as err:
                raise type(err)(f"{owner}.policies: {err}") from None
        for task in self.tasks:
            check_choice(owner, "tasks", task, tuple(TASKS))
        for scenario in self.scenarios:
            if scenario is not None:
                check_choice(owner, "scenarios", scenario, tuple(SCENARIOS))
        for backend in self.backends:
            check_choice(owner, "backends", backend, BACKENDS)
        for name, low in (("sizes", 2), ("seeds", 0)):
            for value in getattr(self, name):
                if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                    raise ValueError(f"{owner}.{name} holds {value!r}: every entry must be an integer "
                                     f">= {low}")
        for sweep in SWEEPS:
            for value in getattr(self, sweep.grid):
                check_range(owner, sweep.grid, value, 0.0, sweep.high, high_open=sweep.high is not None)
        for value in self.bandwidths:
            if value != int(value):
                raise ValueError(f"{owner}.bandwidths holds {value!r}: give whole numbers of neighbours (0: all)")
        for fraction, n in itertools.product(self.failure_fractions, self.sizes):
            if round(fraction * n) > n - 2:
                raise ValueError(f"{owner}.failure_fractions holds {fraction!r}: {round(fraction * n)} of n = {n} "
                                 "drones would fail, leaving fewer than 2")
        for sweep in SWEEPS:
            values = getattr(self, sweep.grid)
            if sweep.mujoco_only and any(values) and "pointmass" in self.backends:
                raise ValueError(f"{owner}.{sweep.grid} = {values!r} needs backends = ('mujoco',): it acts on the "
                                 "quadrotors' bodies, the point-mass backend has none")
        if not isinstance(self.options, EpisodeOptions):
            raise ValueError(f"{owner}.options must be an EpisodeOptions, got {type(self.options).__name__}")
        self._check_configs(owner)

    def _check_configs(self, owner: str) -> None:
        """Every cell's environment configuration is valid (``SwarmEnvConfig`` refuses what would not run, e.g.
        a ring start with too few drones, or an episode beyond its step limit), checked before any cell
        runs: once per configuration (policies and seeds do not change it)."""
        sweeps = list(itertools.product(*(getattr(self, s.grid) for s in SWEEPS)))
        for backend, task, scenario, n, values in itertools.product(self.backends, self.tasks, self.scenarios,
                                                                    self.sizes, sweeps):
            cell = Cell(self.policies[0], task, scenario, int(n), self.seeds[0], backend,
                        **dict(zip(SWEEP_NAMES, map(float, values), strict=True)))
            try:
                cell.config(self.options)
            except ValueError as err:
                where = "|".join(part for part in cell.key.split("|")[1:] if not part.startswith("seed="))
                raise ValueError(f"{owner}: the cells {where} cannot run: {err}") from None

    @property
    def n_cells(self) -> int:
        """How many cells the grid has (without expanding them)."""
        return math.prod(len(getattr(self, name)) for name in (
            "policies", "tasks", "scenarios", "sizes", "seeds", "backends", *(s.grid for s in SWEEPS)))

    def cells(self) -> list[Cell]:
        """Every cell, seeds innermost (a partial run covers whole groups early)."""
        sweeps = [dict(zip(SWEEP_NAMES, map(float, values), strict=True))
                  for values in itertools.product(*(getattr(self, s.grid) for s in SWEEPS))]
        return [Cell(policy, task, scenario, int(n), int(seed), backend, **values)
                for backend in self.backends for task in self.tasks for scenario in self.scenarios
                for n in self.sizes for values in sweeps for policy in self.policies for seed in self.seeds]

    def describe(self) -> dict[str, Any]:
        """Plain-dict view (for result files)."""
        out = {f.name: list(getattr(self, f.name)) for f in fields(self) if f.name != "options"}
        out["options"] = asdict(self.options)
        return out

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Grid:
        """A grid from plain values (a TOML table, parsed options): lists, ``"default"`` for no scenario,
        seeds as a list or ``"a-b"`` ranges, and the :class:`EpisodeOptions` fields at the same level.

        Raises:
            ValueError: an unknown name (the message lists the valid ones) or a bad value.
        """
        grid_names = [f.name for f in fields(cls) if f.name != "options"]
        option_names = [f.name for f in fields(EpisodeOptions)]
        unknown = sorted(set(values) - set(grid_names) - set(option_names))
        if unknown:
            raise ValueError(f"unknown grid option(s) {unknown}: valid are {grid_names + option_names}")
        kwargs: dict[str, Any] = {}
        for name in grid_names:
            if values.get(name) is None:
                continue
            value = values[name]
            if isinstance(value, Mapping) or not isinstance(value, (str, int, float, list, tuple)):
                raise ValueError(f"{name} = {value!r} is invalid: give a value or a list of values")
            items = [value] if isinstance(value, (str, int, float)) else list(value)
            for item in items:
                if isinstance(item, (Mapping, list, tuple)):
                    raise ValueError(f"{name} holds {item!r}: give plain values (numbers or names), not tables "
                                     "or lists")
            if name == "seeds":
                items = parse_seeds(items)
            elif name == "scenarios":
                items = [None if s in (None, DEFAULT_SCENARIO) else s for s in items]
            kwargs[name] = tuple(items)
        options = {k: values[k] for k in option_names if values.get(k) is not None}
        return cls(**kwargs, options=EpisodeOptions(**options))


def parse_seeds(items: Iterable[int | str]) -> list[int]:
    """Seeds from ints and ``"a-b"`` inclusive ranges: ``[0, "3-5"] -> [0, 3, 4, 5]``.

    Raises:
        ValueError: an entry that is not a whole number >= 0 or a range, or more than :data:`MAX_CELLS`
            seeds in all (checked before a range is expanded).
    """
    seeds: list[int] = []
    for item in items:
        if isinstance(item, str) and "-" in item.strip().strip("-"):
            low, high = item.split("-", 1)
            if not (low.strip().isdigit() and high.strip().isdigit()) or int(high) < int(low):
                raise ValueError(f"seeds: range {item!r} is invalid: write it as 'first-last', e.g. '0-19'")
            _check_cell_count("Grid", len(seeds) + int(high) - int(low) + 1, "seeds")
            seeds.extend(range(int(low), int(high) + 1))
            continue
        whole = (isinstance(item, (int, np.integer)) and not isinstance(item, bool)) or (
            isinstance(item, str) and item.strip().isdigit())
        number = int(item) if whole else None
        if number is None or number < 0:
            raise ValueError(f"seeds: {item!r} is invalid: give whole numbers >= 0 or 'first-last' ranges, "
                             "e.g. [0, 1] or '0-19'")
        seeds.append(number)
        _check_cell_count("Grid", len(seeds), "seeds")
    return seeds


def _check_cell_count(owner: str, count: int, name: str) -> None:
    if count > MAX_CELLS:
        raise ValueError(f"{owner}: {name} would make a grid of more than {MAX_CELLS} cells (the limit, "
                         "herdsim.envs.bench.MAX_CELLS): split it into several runs, e.g. fewer --seeds at a "
                         "time into the same --out")


_TEXT_FIELDS = ("policies", "tasks", "scenarios", "backends")


def _check_entry_type(owner: str, name: str, item: object) -> None:
    """``ValueError`` naming ``owner.name`` if ``item`` has the wrong type for that grid field."""
    if name in _TEXT_FIELDS:
        ok = isinstance(item, str) or (item is None and name == "scenarios")
        kind = "names (strings)"
    elif name in ("sizes", "seeds"):
        ok = isinstance(item, (int, np.integer)) and not isinstance(item, bool)
        kind = "integers"
    else:
        ok = isinstance(item, (int, float, np.integer, np.floating)) and not isinstance(item, bool)
        kind = "numbers"
    if not ok:
        raise ValueError(f"{owner}.{name} holds {item!r}: every entry must be one of {kind}")


# ------------------------------------------------------------------------------------------------
# policies


class IdlePolicy:
    """Zero acceleration for every drone: the swarm keeps its start (the do-nothing floor)."""

    name = "idle"

    def __init__(self, n: int, act_dim: int) -> None:
        self.n, self.act_dim = n, act_dim

    def reset(self, view: SwarmView | None = None) -> None:
        """Stateless."""

    def __call__(self, obs: np.ndarray, view: SwarmView | None = None) -> np.ndarray:
        return np.zeros((self.n, self.act_dim), dtype=np.float32)


def check_policy_name(name: str) -> None:
    """``ValueError`` unless ``name`` is a known policy or ``learned:<existing file>``."""
    if not isinstance(name, str):
        raise ValueError(f"policy {name!r} is invalid: give a policy name (a string)")
    if name.startswith(LEARNED_PREFIX):
        path = Path(name[len(LEARNED_PREFIX):])
        if not path.is_file():
            raise FileNotFoundError(f"policy {name!r}: no checkpoint at {str(path)!r}")
        _learned(name)  # torch is there to load it
        return
    if name not in BASE_POLICIES:
        raise ValueError(f"unknown policy {name!r}: choose one of {', '.join(BASE_POLICIES)} "
                         f"or {LEARNED_PREFIX}<checkpoint.pt>")
    if name == "ppo":
        path = _learned(name).shipped_path(name)
        if not path.is_file():
            raise FileNotFoundError(f"policy 'ppo': the shipped checkpoint {path} is missing; train one with "
                                    "herdsim train, or use learned:<checkpoint.pt>")


def _learned(name: str):
    """:mod:`herdsim.controllers.learned` (torch is needed only for learned policies)."""
    try:
        from herdsim.controllers import learned
    except ImportError as err:
        raise MissingDependencyError(f"policy {name!r} needs torch: pip install 'herdsim[rl]'") from err
    return learned


def make_policy(name: str, core: SingleWorldCore, seed: int) -> Policy:
    """A fresh policy by name for an episode of ``core``.

    Args:
        name: one of :data:`BASE_POLICIES` or ``learned:<path>``.
        core: the env core (its action box and size).
        seed: the episode seed (the random policy draws from its own generator derived from it).
    """
    check_policy_name(name)
    if name in SCRIPTED_POLICIES:
        return scripted_policy(name, core.config.spec)  # the env's r_s and sectors, never other ones
    if name == "random":
        rng = np.random.default_rng([seed, 0x5EED])
        return RandomPolicy(core.action_low, core.action_high, core.n, rng)
    if name == "idle":
        return IdlePolicy(core.n, core.act_dim)
    learned = _learned(name)
    path = learned.shipped_path(name) if name in learned.SHIPPED else Path(name[len(LEARNED_PREFIX):])
    return learned.load_policy(path, name)


# ------------------------------------------------------------------------------------------------
# one cell


def run_cell(cell: Cell, options: EpisodeOptions, video: str | os.PathLike | None = None,
             video_fps: float = 25.0) -> dict[str, Any]:
    """Run one episode and summarise it as a flat row (keys :data:`ROW_FIELDS`).

    Results (NaN where undefined):

    - ``return``: the episode's reward summed over steps, per drone (team mean; lost drones add 0).
    - ``m1``, ``m2``, ``m3``, ``components``, ``void``, ``min_distance``, ``negotiation_pos_error``: the
      :func:`herdsim.envs.metrics.snapshot` of the live drones at the end (horizontal, swarm units).
    - ``min_distance_episode``: the smallest horizontal distance between two live drones at any step.
    - ``collisions``: drones lost to collisions; ``failed``: drones lost to their scheduled failure;
      ``lost``: drones lost to any cause (failures included); ``alive``: left.
    - ``success``: 1 when no drone was lost other than by a failure and the live swarm ends as one
      connected component, else 0; ``fragmented``: 1 when it ends in more than one component.
    - ``settle_time``: first time after which M2 stays within ``settle_tolerance`` of its final value.
    - ``tracking_error``: ‖centroid − p_ref‖ at the end (tasks with a reference); ``_mean``: its mean
      over the samples.
    - ``steps``, ``sim_seconds``, ``wall_s``: control steps, simulated and wall-clock seconds.

    Args:
        cell: what to run.
        options: the grid's shared settings.
        video: write an mp4 of the episode here (None: no rendering).
        video_fps: frames per simulated second of the video.
    """
    start = time.perf_counter()
    core = SingleWorldCore(cell.config(options))
    try:
        obs, _ = core.reset(np.random.default_rng(cell.seed))
        policy = make_policy(cell.policy, core, cell.seed)
        policy.reset(core.view(measured=True))  # with sensing noise, state-based laws see measured states
        sample_every = max(1, round(options.sample_seconds * options.control_rate_hz))
        frame_every = max(1, round(options.control_rate_hz / video_fps))
        samples = [_sample(core)]
        total, collisions, failed, lost = 0.0, 0, 0, 0
        closest = _closest(core.view().positions, core.alive)
        with _video_writer(video, options.control_rate_hz / frame_every) as writer:
            if writer is not None:
                writer.append(core.render())
            while True:
                step = core.step(policy(obs, core.view(measured=True)))
                obs = step.obs
                total += float(step.reward[step.acted].sum()) / core.n
                collisions += int(step.causes["collision"].sum())
                failed += int(step.causes["failure"].sum())
                lost += int(step.terminated.sum())
                ctx = core.context
                if step.terminated.any():  # the step's graph has lost the terminated drones' edges
                    closest = min(closest, _closest(ctx.positions, ctx.acted))
                elif ctx.graph.distance.size:
                    closest = min(closest, float(ctx.graph.distance.min()))
                ended = step.truncated or not core.alive.any()
                if core.steps % sample_every == 0 or ended:
                    samples.append(_sample(core))
                if writer is not None and (core.steps % frame_every == 0 or ended):
                    writer.append(core.render())
                if ended:
                    break
        final = core.metrics() if core.alive.sum() >= 2 else {}
    finally:
        core.close()
    times, m2, track = (np.array(column, dtype=float) for column in zip(*samples, strict=True))
    components = final.get("components", math.nan)
    row: dict[str, Any] = {"key": cell.key, **asdict(cell), "scenario": cell.scenario or DEFAULT_SCENARIO}
    row.update({name: float(final.get(name, math.nan)) for name in
                ("m1", "m2", "m3", "components", "void", "min_distance", "negotiation_pos_error")})
    row.update(
        {"return": total, "min_distance_episode": closest, "collisions": collisions, "lost": lost,
         "failed": failed, "alive": int(core.alive.sum()), "success": int(lost == failed and components == 1.0),
         "fragmented": int(components > 1.0), "steps": core.steps, "sim_seconds": core.time,
         "settle_time": metrics.settle_time(times, m2, options.settle_tolerance) if np.isfinite(m2).all()
         else math.nan,
         "tracking_error": float(track[-1]),
         "tracking_error_mean": float(track.mean()) if np.isfinite(track).all() else math.nan,
         "wall_s": time.perf_counter() - start})
    return {name: row[name] for name in ROW_FIELDS}


def _video_writer(path: str | os.PathLike | None, fps: float) -> contextlib.AbstractContextManager:
    """A :class:`~herdsim.envs.video.VideoWriter` context (None: a context yielding None)."""
    if path is None:
        return contextlib.nullcontext(None)
    from herdsim.envs.video import VideoWriter

    return VideoWriter(path, fps=fps)


def _closest(positions: np.ndarray, alive: np.ndarray) -> float:
    """Smallest distance between two of the ``alive`` drones (inf for fewer than two)."""
    live = positions[alive, :2]
    return metrics.min_pairwise_distance(live) if live.shape[0] >= 2 else math.inf


def _sample(core: SingleWorldCore) -> tuple[float, float, float]:
    """``(time, M2, tracking error)`` of the live drones now (NaN where undefined)."""
    view = core.view()
    live = view.positions[view.alive]
    if live.shape[0] < 2:
        return core.time, math.nan, math.nan
    m2 = metrics.swarm_radius_m2(live)
    error = math.nan
    if view.reference is not None:
        error = float(np.linalg.norm(live.mean(axis=0) - np.asarray(view.reference(view.time).position)))
    return core.time, m2, error


# ------------------------------------------------------------------------------------------------
# the result store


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
    """Run every cell of ``grid`` not yet stored in ``out`` and store each row as it arrives.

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
        done = store.done
        pending = [cell for cell in cells if cell.key not in done]
        ran: list[str] = []
        try:
            with tqdm(total=len(cells), initial=len(cells) - len(pending), desc="bench", unit="cell",
                      disable=not progress, dynamic_ncols=True) as bar, contextlib.closing(
                          execute(pending, grid.options, workers=workers, ray=ray, ray_address=ray_address)) as rows:
                for row in rows:
                    store.append(row)
                    ran.append(row["key"])
                    bar.update()
                    if on_row is not None:
                        on_row(row)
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


# ------------------------------------------------------------------------------------------------
# the leaderboard

GROUP_FIELDS = ("task", "backend", "scenario", "n", *SWEEP_NAMES, "policy")
"""A leaderboard row aggregates the seeds of one of these combinations."""

RATE_FIELDS = ("success", "fragmented")
"""0/1 results shown as counts over the seeds."""

LEADERBOARD_COLUMNS = {
    "success": "intact & one group", "fragmented": "fragmented", "components": "components",
    "collisions": "collisions",
    "m1": "M1 [m]", "m2": "M2 [m]", "void": "void", "min_distance_episode": "min dist [m]",
    "settle_time": "settle [s]", "tracking_error": "track err [m]", "negotiation_pos_error": "neg. err [m]",
    "return": "return", "wall_s": "wall [s]",
}
"""Result field → leaderboard header (columns with no finite value are left out of the table)."""


def mean_interval(values: Iterable[float], level: float = 0.95) -> tuple[float, float, int]:
    """Mean and half-width of its two-sided t-interval over the finite ``values``.

    Returns:
        ``(mean, half_width, count)``; NaN mean for no finite value, NaN half-width for fewer than two.
    """
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, 0
    if x.size == 1:
        return float(x[0]), math.nan, 1
    half = float(stats.t.ppf(0.5 + level / 2.0, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean()), half, int(x.size)


def leaderboard(rows: Iterable[Mapping[str, Any]], grid: Grid | None = None) -> list[dict[str, Any]]:
    """One entry per (task, backend, scenario, n, loss, delay, noise, failure, policy): seed counts, rates and
    mean ± 95 % interval.

    Args:
        rows: cell rows (from :func:`run_grid` or ``results.csv``).
        grid: order the entries as the grid lists its values (default: order of first appearance).

    Returns:
        Entries with the group fields, ``seeds``, for each rate field ``<name>`` (a fraction) and
        ``<name>_count``, and for every other leaderboard field ``<name>`` (mean) and ``<name>_ci``
        (half-width of the 95 % interval).
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[f] for f in GROUP_FIELDS), []).append(row)
    entries = []
    for key, members in groups.items():
        entry: dict[str, Any] = dict(zip(GROUP_FIELDS, key, strict=True))
        entry["seeds"] = len(members)
        for name in LEADERBOARD_COLUMNS:
            values = [float(m[name]) for m in members]
            if name in RATE_FIELDS:
                entry[name], entry[f"{name}_count"] = float(np.mean(values)), int(sum(values))
            else:
                entry[name], entry[f"{name}_ci"], _ = mean_interval(values)
        entries.append(entry)
    if grid is not None:
        rank = {"task": grid.tasks, "backend": grid.backends, "n": grid.sizes, "policy": grid.policies,
                **{s.name: getattr(grid, s.grid) for s in SWEEPS},
                "scenario": tuple(s or DEFAULT_SCENARIO for s in grid.scenarios)}
        entries.sort(key=lambda e: tuple(_index(rank[f], e[f]) for f in GROUP_FIELDS))
    return entries


def _index(values: Sequence, value: object) -> int:
    return values.index(value) if value in values else len(values)


def leaderboard_markdown(entries: Sequence[Mapping[str, Any]]) -> str:
    """The leaderboard as a Markdown table: ``k/N`` for rates, ``mean ± half-width`` otherwise."""
    shown = [name for name in LEADERBOARD_COLUMNS
             if name in RATE_FIELDS or any(math.isfinite(e[name]) for e in entries)]
    identity = ["policy", "task", "backend", "scenario", "n"]
    swept = [name for name in SWEEP_NAMES if any(e[name] for e in entries)]  # columns of the swept axes
    identity += swept
    head = [*identity, "seeds", *(LEADERBOARD_COLUMNS[c] for c in shown)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in entries:
        cells = [f"{e[f]:g}" if f in swept else str(e[f]) for f in (*identity, "seeds")]
        for name in shown:
            if name in RATE_FIELDS:
                cells.append(f"{e[f'{name}_count']}/{e['seeds']}")
            else:
                cells.append(_format(e[name], e[f"{name}_ci"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _format(mean: float, half: float) -> str:
    if not math.isfinite(mean):
        return "—"
    digits = _digits(half if math.isfinite(half) and half > 0 else abs(mean))
    text = f"{mean:.{digits}f}"
    return text if not math.isfinite(half) else f"{text} ± {half:.{digits}f}"


def _digits(scale: float) -> int:
    """Decimals that show two significant figures of ``scale`` (0 to 3)."""
    if scale <= 0 or not math.isfinite(scale):
        return 2
    return int(min(3, max(0, 1 - math.floor(math.log10(scale)))))
