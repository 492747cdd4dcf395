"""Issue 13: random TOML files for ``herdsim fly`` and ``herdsim bench`` (field names right and wrong, values
of every TOML type): each is accepted or refused with one single-line ``ValueError`` (or ``OSError``, the
other exit-2 error of the command line) that names a field of the file; none hangs, none leaves a file.

The checks stop at each command's validation entry point (``load_mission_config``, ``bench.resolve``): what
they accept is what the command would run."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import tempfile
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from herdsim.envs.flight import NESTED, MissionConfig, load_mission_config
from herdsim.scripts.bench import cli as bench_cli
from herdsim.scripts.bench.grid import MAX_CELLS, EpisodeOptions, Grid

BUDGET_S = 60
"""Most seconds one example may take before it counts as hung (a bound for a failure, not a timing claim)."""


@contextlib.contextmanager
def budget(seconds: int = BUDGET_S):
    def expire(signum, frame):
        raise TimeoutError(f"one configuration took more than {seconds} s to validate")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def toml_key(key: str) -> str:
    return json.dumps(key, ensure_ascii=False)


def toml_value(value) -> str:
    """A TOML literal of ``value`` (bool, int, float, str, list, dict as an inline table)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"


def toml_text(data: dict) -> str:
    return "".join(f"{toml_key(k)} = {toml_value(v)}\n" for k, v in data.items())


def keys_of(data) -> set[str]:
    """Every key of ``data``, nested tables included."""
    if isinstance(data, dict):
        return set(data) | {k for v in data.values() for k in keys_of(v)}
    if isinstance(data, list):
        return {k for v in data for k in keys_of(v)}
    return set()


TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=12)
NAMES = ["idle", "shepherding", "olfati", "random", "default", "case1", "aggregate", "track", "pointmass",
         "mujoco", "0-3", "2-1", "-1", "3", "nope"]
SCALARS = st.one_of(
    st.booleans(), st.integers(-5, 60), st.integers(-2**63, 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(0.0, 1.0), st.sampled_from(NAMES), TEXT)


def values(depth: int = 2):
    if depth == 0:
        return SCALARS
    inner = values(depth - 1)
    return st.one_of(SCALARS, st.lists(inner, max_size=4),
                     st.dictionaries(st.one_of(st.sampled_from(["a", "time", "robots", "loss"]), TEXT), inner,
                                     max_size=3))


BENCH_KEYS = ([f.name for f in fields(Grid) if f.name != "options"] + [f.name for f in fields(EpisodeOptions)]
              + list(bench_cli.RUN_KEYS))


def mission_keys() -> list[str]:
    names = [f.name for f in fields(MissionConfig)]
    for nested in NESTED.values():
        for kind in nested.values():
            with contextlib.suppress(TypeError):
                names += [f.name for f in fields(kind)]
    return sorted(set(names))


FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def check_refusal(err: BaseException, data: dict, path: Path) -> None:
    message = str(err)
    assert "\n" not in message, message
    named = keys_of(data) | {"bench"}
    assert any((key and key in message) or repr(key) in message for key in named), (
        f"{message!r} names none of {sorted(named)}")


@FUZZ
@given(st.dictionaries(st.one_of(st.sampled_from(BENCH_KEYS), TEXT), values(), min_size=1, max_size=4),
       st.booleans())
def test_random_bench_config_runs_or_names_the_field(data, in_table):
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.toml"
        path.write_text("[bench]\n" + toml_text(data) if in_table else toml_text(data), encoding="utf-8")
        args = parser.parse_args(["--config", str(path)])
        try:
            with budget():
                grid, run_settings = bench_cli.resolve(args)
        except (ValueError, OSError) as err:
            check_refusal(err, data, path)
            assert str(path) in str(err)  # every option came from the file: the message names it
        else:
            assert isinstance(grid, Grid) and grid.n_cells <= MAX_CELLS
            assert isinstance(run_settings["video"], list)
        assert [p.name for p in Path(folder).iterdir()] == ["bench.toml"]  # validation writes nothing


def mission_data():
    keys = st.one_of(st.sampled_from(mission_keys()), TEXT)
    nested = st.sampled_from(sorted(NESTED[MissionConfig]))
    return st.one_of(
        st.dictionaries(keys, values(), min_size=1, max_size=4),
        st.builds(lambda table, inner: {table: inner}, nested, st.dictionaries(keys, values(), max_size=3)))


@FUZZ
@given(mission_data())
def test_random_fly_config_runs_or_names_the_field(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fly.toml"
        path.write_text(toml_text(data), encoding="utf-8")
        try:
            with budget():
                config = load_mission_config(path)
        except (ValueError, OSError) as err:
            assert str(err).startswith(f"configuration file {str(path)!r}")
            check_refusal(err, data, path)
        else:
            assert isinstance(config, MissionConfig)
        assert [p.name for p in Path(folder).iterdir()] == ["fly.toml"]


@pytest.mark.parametrize("text", [b"\x00\x01\x02", b"\xff\xfe\xfd", b"seed = 1.5\n", b"[physics\n"])
def test_hand_picked_fly_files(tmp_path, text):
    path = tmp_path / "fly.toml"
    path.write_bytes(text)
    with pytest.raises(ValueError) as info:
        load_mission_config(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
