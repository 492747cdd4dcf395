"""The grid: the benchmark's axes (policies, tasks, scenarios, sizes, seeds, backends, the robustness
sweeps), its cells and their episode options, and the row format every cell fills."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from herdsim.controllers.base import check_choice, check_range
from herdsim.controllers.comms import CommsParams
from herdsim.controllers.policies import SCRIPTED_POLICIES
from herdsim.controllers.sensing import SensingParams
from herdsim.envs.benchmark.faults import RandomFailures
from herdsim.envs.benchmark.scenarios import SCENARIOS
from herdsim.envs.benchmark.tasks import TASKS
from herdsim.envs.io import MissingDependencyError
from herdsim.envs.physics.disturbances import VehicleRandomization, WindConfig
from herdsim.envs.swarm_env import BACKENDS, SwarmEnvConfig

SHIPPED_POLICIES = ("ppo", "bc", "mappo", "ippo", "masac")
"""Learned policies shipped as checkpoints (the keys of ``herdsim.controllers.learned.SHIPPED``; torch needed)."""

BASE_POLICIES = (*SCRIPTED_POLICIES, "random", "idle", *SHIPPED_POLICIES)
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
    "negotiation_pos_error", "steps", "sim_seconds", "wall_s", "m2_mean", "m1_mean", "separation_mean", "cost",
    "idle_cost", "shepherding_cost", "score",
)
"""Per-cell results, in column order (see :func:`run_cell` for their meaning)."""

ROW_FIELDS = ("key", *KEY_FIELDS, *RESULT_FIELDS)
"""Columns of ``results.csv``."""

LEGACY_DEFAULTS: dict[str, Any] = {"delay": 0.0, "bandwidth": 0.0, "noise": 0.0, "failure": 0.0, "blind": 0.0,
                                   "gust": 0.0, "spread": 0.0, "failed": 0, "m2_mean": math.nan, "m1_mean": math.nan,
                                   "separation_mean": math.nan, "cost": math.nan,
                                   "idle_cost": math.nan, "shepherding_cost": math.nan, "score": math.nan}
"""Columns added after the first format, with the value every older row had (used to upgrade old files). Rows
from before the normalised score read with NaN ``m2_mean`` and score columns: their episodes did not record
the episode means the cost needs (rerun them with ``--force`` to score them)."""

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
    """Keys of :data:`herdsim.envs.benchmark.tasks.TASKS`."""
    scenarios: tuple[str | None, ...] = (None,)
    """Keys of :data:`herdsim.envs.benchmark.scenarios.SCENARIOS`, or None for the task's default layout."""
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
                swept = "".join(f", {s.grid} = {v:g}" for s, v in zip(SWEEPS, values, strict=True) if v)
                raise ValueError(f"{owner}: the cells {where} cannot run (backends = {backend!r}, tasks = {task!r}, "
                                 f"scenarios = {scenario!r}, sizes = {n}{swept}): {err}") from None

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
                         "herdsim.scripts.bench.grid.MAX_CELLS): split it into several runs, e.g. fewer --seeds at a "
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
    if name in SHIPPED_POLICIES:
        path = _learned(name).shipped_path(name)
        if not path.is_file():
            raise FileNotFoundError(f"policy {name!r}: the shipped checkpoint {path} is missing; train one with "
                                    f"herdsim train --algorithm {name}, or use learned:<checkpoint.pt>")


def _learned(name: str):
    """:mod:`herdsim.controllers.learned` (torch is needed only for learned policies)."""
    try:
        from herdsim.controllers import learned
    except ImportError as err:
        raise MissingDependencyError(f"policy {name!r} needs torch: pip install 'herdsim[rl]'") from err
    return learned
