"""The bench harness's robustness axes (issue 6): radio delay, sensing noise and failure fraction besides
packet loss — their cells, rows, resumption, leaderboard columns, degradation plots and flags."""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np
import pytest

from herdsim.envs.benchmark.faults import RandomFailures
from herdsim.scripts.bench import cli as bench_cli
from herdsim.scripts.bench.episode import run_cell
from herdsim.scripts.bench.execution import run_grid
from herdsim.scripts.bench.grid import LEGACY_DEFAULTS, ROW_FIELDS, SWEEP_NAMES, Cell, EpisodeOptions, Grid
from herdsim.scripts.bench.leaderboard import leaderboard, leaderboard_markdown

OPTIONS = EpisodeOptions(episode_seconds=3.0)


def parse(*flags: str) -> tuple[Grid, dict]:
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    return bench_cli.resolve(parser.parse_args(list(flags)))


def test_cells_configure_the_radio_sensing_and_failures():
    cell = Cell("shepherding", "aggregate", None, 10, 0, "pointmass", loss=0.2, delay=0.1, noise=0.05, failure=0.2)
    assert cell.key == "shepherding|aggregate|default|n=10|seed=0|pointmass|loss=0.2|delay=0.1|noise=0.05|failure=0.2"
    config = cell.config(OPTIONS)
    assert (config.comms.loss, config.comms.delay) == (0.2, 0.1)
    s = config.sensing
    assert (s.position_noise, s.velocity_noise, s.self_position_noise, s.self_velocity_noise) == (0.05,) * 4
    assert config.failures == RandomFailures(0.2, time=1.5)  # half-way through the 3 s episode
    assert Cell("idle", "aggregate", None, 10, 0, "pointmass", failure=0.2).config(
        EpisodeOptions(failure_time=0.7)).failures.time == 0.7
    assert Cell("idle", "track", None, 10, 0, "pointmass", failure=0.2).config(
        EpisodeOptions()).failures.time == 30.0  # the track task's 60 s
    ideal = Cell("shepherding", "aggregate", None, 10, 0, "pointmass").config(OPTIONS)
    assert ideal.comms is None and ideal.sensing is None and ideal.failures is None
    assert Cell("shepherding", "aggregate", None, 10, 0, "pointmass").key.endswith("|pointmass")  # keys as before


def test_sweep_grid_rows_degrade_resume_and_plot(tmp_path):
    grid = Grid(policies=("shepherding",), sizes=(8,), seeds=(0,), delays=(0.0, 0.1), noises=(0.0, 0.2),
                failure_fractions=(0.0, 0.25), options=OPTIONS)
    report = run_grid(grid, tmp_path, workers=1, progress=False)
    assert len(report.ran) == 8 and not report.skipped
    rows = {(r["delay"], r["noise"], r["failure"]): r for r in report.rows}
    assert set(rows) == {(d, s, f) for d in (0.0, 0.1) for s in (0.0, 0.2) for f in (0.0, 0.25)}
    ideal = rows[0.0, 0.0, 0.0]
    for (delay, noise, failure), row in rows.items():
        assert row["failed"] == (2 if failure else 0) and row["alive"] == 8 - row["failed"]
        assert row["lost"] == row["failed"]  # nobody crashed or collided: the failures only
        assert row["success"] == 1 and row["components"] == 1.0  # the survivors hold together
        # every axis changes the episode, each its own way (measured: ideal 81.17 per drone; the delay alone
        # 80.78, the noise alone 80.46, both 79.92; with 2 of 8 drones failing half-way 68.9 to 69.7, since a
        # failed drone earns no more alive bonus: 2 drones x 75 steps x (1 - its ~0.4 of penalties) / 8)
        if failure:
            assert ideal["return"] - 14.0 < row["return"] < ideal["return"] - 8.0
            assert row["m2"] < ideal["m2"] - 0.3  # the six survivors gather tighter (2.98-3.03 m vs 3.62 m)
        elif delay or noise:
            assert ideal["return"] - 2.0 < row["return"] < ideal["return"] - 0.03  # a worse radio or sensing costs
    late = rows[0.1, 0.0, 0.0]
    assert late["key"].endswith("|delay=0.1")
    assert late["m2"] == pytest.approx(ideal["m2"], rel=0.01)  # a 0.1 s delay keeps the final shape (-0.25 %)
    again = run_cell(Cell("shepherding", "aggregate", None, 8, 0, "pointmass", noise=0.2), OPTIONS)
    stored = rows[0.0, 0.2, 0.0]
    for name, value in again.items():  # noise is seeded: the same row (the grid adds the references' columns)
        if name not in ("wall_s", "idle_cost", "shepherding_cost", "score"):
            assert value == stored[name] or (isinstance(value, float) and np.isnan(value) and np.isnan(stored[name]))
    assert stored["score"] == 1.0 and stored["shepherding_cost"] == again["cost"]  # its own reference, same noise

    resumed = run_grid(grid, tmp_path, workers=1, progress=False)
    assert resumed.ran == [] and len(resumed.skipped) == 8
    wider = Grid(policies=("shepherding",), sizes=(8,), seeds=(0,), delays=(0.0, 0.1), noises=(0.0, 0.2, 0.4),
                 failure_fractions=(0.0, 0.25), options=OPTIONS)
    more = run_grid(wider, tmp_path, workers=1, progress=False)
    assert len(more.ran) == 4 and all("|noise=0.4" in key for key in more.ran) and len(more.rows) == 12
    with open(tmp_path / "results.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 12

    board = leaderboard(more.rows, wider)
    assert [(e["delay"], e["noise"], e["failure"]) for e in board][:3] == [(0.0, 0.0, 0.0), (0.0, 0.0, 0.25),
                                                                           (0.0, 0.2, 0.0)]
    assert "| n | delay | noise | failure | seeds |" in leaderboard_markdown(board).splitlines()[0]
    one_axis = [e for e in board if sum(bool(e[name]) for name in SWEEP_NAMES) <= 1]  # fewer figures to draw
    written = bench_cli.draw(one_axis, tmp_path)
    names = {p.rsplit("/", 1)[-1] for p in written}
    for name in ("degradation_delay_aggregate_pointmass_default_n8.png",
                 "degradation_noise_aggregate_pointmass_default_n8.png",
                 "degradation_failure_aggregate_pointmass_default_n8.png",
                 "size_aggregate_pointmass_default_noise0.2.png"):
        assert name in names and (tmp_path / name).stat().st_size > 10_000, name
    assert not any(n.startswith("degradation_aggregate") for n in names)  # no packet-loss sweep here
    assert bench_cli._suffix({"loss": 0.0, "delay": 0.1, "noise": 0.0, "failure": 0.25}) == "_delay0.1_failure0.25"


def test_results_of_the_older_format_are_upgraded_and_resumed(tmp_path):
    grid = Grid(policies=("idle",), sizes=(4,), seeds=(0, 1), options=EpisodeOptions(episode_seconds=0.5))
    first = run_grid(grid, tmp_path, workers=1, progress=False)
    csv_path, json_path = tmp_path / "results.csv", tmp_path / "results.json"
    with open(csv_path, newline="") as fh:  # write the file as the first format had it
        old = [{k: v for k, v in row.items() if k not in LEGACY_DEFAULTS} for row in csv.DictReader(fh)]
    with open(csv_path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=[f for f in ROW_FIELDS if f not in LEGACY_DEFAULTS])
        writer.writeheader()
        writer.writerows(old)
    stored = json.loads(json_path.read_text())
    del stored["options"]["failure_time"]
    json_path.write_text(json.dumps(stored))

    resumed = run_grid(grid, tmp_path, workers=1, progress=False)
    assert resumed.ran == [] and sorted(resumed.skipped) == sorted(first.ran)
    with open(csv_path, newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == ROW_FIELDS and all(r["failed"] == "0" for r in reader)
    assert [r["m2"] for r in resumed.rows] == [r["m2"] for r in first.rows]
    with open(csv_path, "w", newline="") as fh:  # an unrelated layout is still refused
        fh.write("key,policy,colour\n")
    with pytest.raises(ValueError, match="--force"):
        run_grid(grid, tmp_path, workers=1, progress=False)


def test_flags_and_config_file_for_the_sweeps(tmp_path):
    grid, settings = parse("--policies", "shepherding", "--losses", "0", "0.2", "--delays", "0", "0.05",
                           "--noises", "0", "0.1", "--failure-fractions", "0", "0.1", "--failure-time", "4",
                           "--seeds", "0")
    assert (grid.losses, grid.delays, grid.noises, grid.failure_fractions) == ((0.0, 0.2), (0.0, 0.05), (0.0, 0.1),
                                                                               (0.0, 0.1))
    assert grid.options.failure_time == 4.0 and len(grid.cells()) == 16
    line = bench_cli.command_line(grid, settings)
    for part in ("--losses 0 0.2", "--delays 0 0.05", "--noises 0 0.1", "--failure-fractions 0 0.1",
                 "--failure-time 4"):
        assert part in line
    assert parse(*line.split()[2:])[0] == grid  # the command reproduces the grid
    assert "--delays" not in bench_cli.command_line(Grid(policies=("idle",)), settings)
    config = tmp_path / "bench.toml"
    config.write_text('[bench]\npolicies = ["idle"]\ndelays = [0.0, 0.2]\nnoises = 0.1\nfailure_fractions = [0.1]\n'
                      "failure_time = 2.0\n")
    grid, _ = parse("--config", str(config))
    assert (grid.delays, grid.noises, grid.failure_fractions) == ((0.0, 0.2), (0.1,), (0.1,))
    assert grid.options.failure_time == 2.0
    cell = Cell("ppo", "aggregate", None, 20, 0, "pointmass", noise=0.1)
    assert bench_cli.matches(cell, "policy=ppo,noise=0.10") and not bench_cli.matches(cell, "noise=0")
    with pytest.raises(ValueError, match="noise"):
        bench_cli.matches(cell, "noise=loud")


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"delays": [-0.1]}, "Grid.delays"),
        ({"noises": [float("inf")]}, "Grid.noises"),
        ({"failure_fractions": [1.0]}, "Grid.failure_fractions"),
        ({"failure_fractions": [0.7], "sizes": [4]}, "Grid.failure_fractions"),  # 3 of 4 would fail
        ({"losses": [1.0]}, "Grid.losses"),
        ({"failure_time": -1.0}, "EpisodeOptions.failure_time"),
        ({"gusts": [1.0]}, "Grid.gusts"),  # wind needs the MuJoCo backend
        ({"spreads": [0.1]}, "Grid.spreads"),  # so do the vehicles
        ({"spreads": [1.0], "backends": ["mujoco"]}, "Grid.spreads"),
        ({"blind_angles": [360.0]}, "Grid.blind_angles"),
        ({"bandwidths": [1.5]}, "Grid.bandwidths"),
        ({"bandwidths": [-1.0]}, "Grid.bandwidths"),
        ({"gusts": [-1.0], "backends": ["mujoco"]}, "Grid.gusts"),
    ],
)
def test_invalid_sweep_values_name_the_field(values, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        Grid.from_mapping({"policies": ["idle"], **values})


def test_state_based_policies_see_the_sensing_noise_too():
    short = EpisodeOptions(episode_seconds=1.0)
    exact = run_cell(Cell("olfati", "aggregate", None, 8, 0, "pointmass"), short)
    noisy = run_cell(Cell("olfati", "aggregate", None, 8, 0, "pointmass", noise=0.2), short)
    # the noisy measurements make the spacing less even (M1 0.547 -> 0.559 m) and change the reward
    # (-56.94 -> -57.13), without wrecking the episode
    assert exact["m1"] * 1.01 < noisy["m1"] < exact["m1"] * 1.2
    assert 0.03 < abs(noisy["return"] - exact["return"]) < 1.0


def test_every_sweep_is_a_key_field_of_the_rows():
    row = run_cell(Cell("idle", "aggregate", None, 4, 0, "pointmass", delay=0.02), EpisodeOptions(episode_seconds=0.1))
    assert tuple(row) == ROW_FIELDS and all(name in row for name in SWEEP_NAMES)
    assert row["delay"] == 0.02 and row["failed"] == 0 and np.isfinite(row["m2"])


def test_wind_gusts_are_a_mujoco_sweep():
    cell = Cell("idle", "aggregate", None, 4, 0, "mujoco", gust=1.5)
    assert cell.key.endswith("|mujoco|gust=1.5")
    wind = cell.config(OPTIONS).wind
    assert wind.gust_sigma == (1.5, 1.5, 0.0) and wind.mean == (0.0, 0.0, 0.0)
    assert Cell("idle", "aggregate", None, 4, 0, "mujoco").config(OPTIONS).wind is None
    grid, settings = parse("--policies", "idle", "--backends", "mujoco", "--gusts", "0", "2", "--seeds", "0")
    assert grid.gusts == (0.0, 2.0) and len(grid.cells()) == 2
    assert "--gusts 0 2" in bench_cli.command_line(grid, settings)
    short = EpisodeOptions(episode_seconds=1.0)
    moved = []
    for seed in range(4):  # the effect depends on each episode's gust draw: judge it over seeds, not one
        calm, gusty = (run_cell(Cell("idle", "mission", None, 4, seed, "mujoco", gust=g), short) for g in (0.0, 3.0))
        assert gusty["gust"] == 3.0 and calm["gust"] == 0.0
        moved.append(abs(gusty["m2"] - calm["m2"]))
    # the gusts move the drones taking off: measured 0.07-0.33 m of swarm radius in 1 s, mean 0.18 m
    assert 0.1 < np.mean(moved) < 2.0 and min(moved) > 0.01


def test_blind_sector_and_vehicle_spread_sweeps():
    import math

    blind = Cell("shepherding", "aggregate", None, 10, 0, "pointmass", blind=90.0)
    assert blind.key.endswith("|pointmass|blind=90")
    sensing = blind.config(OPTIONS).sensing
    assert sensing.field_of_view == pytest.approx(math.radians(270.0)) and sensing.position_noise == 0.0
    short = EpisodeOptions(episode_seconds=2.0)
    seeing, half_blind = (run_cell(Cell("shepherding", "aggregate", None, 10, 0, "pointmass", blind=b), short)
                          for b in (0.0, 180.0))
    # half the neighbours unseen: those behind no longer hold the drone back, the swarm ends tighter
    # (measured M2 5.01 -> 4.80 m)
    assert half_blind["blind"] == 180.0 and seeing["m2"] - 1.0 < half_blind["m2"] < seeing["m2"] - 0.1
    spread = Cell("idle", "aggregate", None, 4, 0, "mujoco", spread=0.2).config(OPTIONS).vehicles
    assert spread.mass == (0.8, 1.2) and spread.thrust == (0.8, 1.2) and spread.motor_time_constant == (0.8, 1.2)
    grid, settings = parse("--policies", "idle", "--backends", "mujoco", "--spreads", "0", "0.2",
                           "--blind-angles", "0", "60", "--seeds", "0")
    assert grid.spreads == (0.0, 0.2) and grid.blind_angles == (0.0, 60.0) and len(grid.cells()) == 4
    line = bench_cli.command_line(grid, settings)
    assert "--spreads 0 0.2" in line and "--blind-angles 0 60" in line


def test_bandwidth_sweep_limits_the_neighbours_heard():
    cell = Cell("shepherding", "aggregate", None, 20, 0, "pointmass", bandwidth=2.0)
    assert cell.key.endswith("|pointmass|bandwidth=2")
    comms = cell.config(OPTIONS).comms
    assert comms.bandwidth == 2 and comms.loss == 0.0
    assert Cell("shepherding", "aggregate", None, 20, 0, "pointmass").config(OPTIONS).comms is None
    short = EpisodeOptions(episode_seconds=4.0)

    def error(bandwidth: float) -> float:  # mean over three starts of the negotiated centre's error
        rows = [run_cell(Cell("shepherding", "aggregate", None, 20, seed, "pointmass", bandwidth=bandwidth), short)
                for seed in range(3)]
        assert all(r["bandwidth"] == bandwidth for r in rows)
        return float(np.mean([r["negotiation_pos_error"] for r in rows]))

    assert error(1.0) > 1.2 * error(0.0)  # one neighbour heard per sub-step: a slower consensus
    grid, settings = parse("--policies", "shepherding", "--bandwidths", "0", "2", "--seeds", "0")
    assert grid.bandwidths == (0.0, 2.0) and "--bandwidths 0 2" in bench_cli.command_line(grid, settings)
