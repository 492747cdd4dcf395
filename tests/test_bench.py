"""The benchmark harness: grid → rows → leaderboard; values equal a direct run; a killed run resumes."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from herdsim.controllers.policies import SCRIPTED_POLICIES
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.swarm_env import SwarmEnvConfig
from herdsim.scripts.bench import cli as bench_cli
from herdsim.scripts.bench.episode import run_cell
from herdsim.scripts.bench.execution import execute, run_grid
from herdsim.scripts.bench.grid import HOLD_AFTER_ENV, ROW_FIELDS, Cell, EpisodeOptions, Grid, parse_seeds
from herdsim.scripts.bench.leaderboard import leaderboard, leaderboard_markdown, mean_interval


def direct_episode(policy_name: str, n: int, seed: int, seconds: float) -> dict[str, float]:
    """The same episode written out by hand: env core, scripted policy, final metrics and return."""
    core = SingleWorldCore(SwarmEnvConfig(n_drones=n, task="aggregate", episode_seconds=seconds))
    obs, _ = core.reset(np.random.default_rng(seed))
    policy = SCRIPTED_POLICIES[policy_name]()
    policy.reset(core.view())
    total = 0.0
    while True:
        step = core.step(policy(obs, core.view()))
        obs, total = step.obs, total + float(step.reward[step.acted].sum()) / n
        if step.truncated:
            return {**step.info["metrics"], "return": total}


def test_two_policy_two_seed_grid_matches_direct_runs(tmp_path):
    grid = Grid(policies=("shepherding", "olfati"), sizes=(8,), seeds=(0, 1),
                options=EpisodeOptions(episode_seconds=4.0))
    report = run_grid(grid, tmp_path, workers=2, progress=False)  # a process pool, as by default
    assert sorted(report.ran) == sorted(c.key for c in grid.cells()) and not report.skipped
    board = leaderboard(report.rows, grid)
    assert [(e["policy"], e["n"], e["seeds"]) for e in board] == [("shepherding", 8, 2), ("olfati", 8, 2)]
    for entry in board:
        direct = [direct_episode(entry["policy"], 8, seed, 4.0) for seed in (0, 1)]
        for name in ("m1", "m2", "return"):
            values = [d[name] for d in direct]
            assert entry[name] == pytest.approx(np.mean(values), rel=1e-12, abs=1e-12), name
            # two seeds: t(0.975, 1) = 12.706, half-width = t · s / √2 = 12.706 · |a − b| / 2
            assert entry[f"{name}_ci"] == pytest.approx(12.7062 * abs(values[0] - values[1]) / 2, rel=1e-4)
        assert entry["success_count"] == sum(d["components"] == 1.0 for d in direct)
    table = leaderboard_markdown(board)
    # the normalised score first: the scheme is its own reference, 1 on every seed
    assert "| shepherding | aggregate | pointmass | default | 8 | 2 | 1.0 ± 0.0 | 2/2 |" in table
    assert table.count("\n") == 4  # header, rule, two rows
    with open(tmp_path / "results.csv", newline="") as fh:
        stored = list(csv.DictReader(fh))
    assert len(stored) == 4 and tuple(stored[0]) == ROW_FIELDS


def wait_for_rows(proc: subprocess.Popen, results, rows: int) -> None:
    """Wait (no deadline: the run holds there) until ``results`` has ``rows`` rows, failing if ``proc`` ends."""
    while not (results.exists() and results.read_text().count("\n") >= rows + 1):  # header + rows
        assert proc.poll() is None, f"the run ended (status {proc.returncode}) before storing {rows} rows"
        time.sleep(0.05)


def test_killed_run_resumes_without_repeating_finished_cells(tmp_path):
    out = tmp_path / "bench"
    args = ["--policies", "shepherding", "idle", "--sizes", "6", "--seeds", "0-5", "--seconds", "6",
            "--workers", "1", "--out", str(out), "--no-plots", "--no-progress"]
    # the test hook holds the run after its second row, so the kill lands after a known row on any machine
    proc = subprocess.Popen([sys.executable, "-m", "herdsim.scripts.cli", "bench", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, HOLD_AFTER_ENV: "2"})
    results = out / "results.csv"
    wait_for_rows(proc, results, 2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = results.read_text().splitlines()
    assert len(before) == 3, "the run is killed after its second row"
    with open(results, "a") as fh:  # a row cut off by the kill
        fh.write("shepherding|aggregate|default|n=6|seed=5|pointmass,shep")
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    grid, _ = bench_cli.resolve(parser.parse_args(args))
    report = run_grid(grid, out, workers=1, progress=False)
    done_before = {line.split(",")[0] for line in before[1:]}
    assert set(report.skipped) == done_before
    assert set(report.ran) == {c.key for c in grid.cells()} - done_before
    after = results.read_text().splitlines()
    assert after[:len(before)] == before  # finished rows untouched
    assert len(after) == 13 and len({line.split(",")[0] for line in after[1:]}) == 12
    again = run_grid(grid, out, workers=1, progress=False)
    assert again.ran == [] and len(again.rows) == 12


def test_results_from_other_episode_options_are_refused(tmp_path):
    grid = Grid(policies=("idle",), sizes=(4,), seeds=(0,), options=EpisodeOptions(episode_seconds=0.5))
    run_grid(grid, tmp_path, workers=1, progress=False)
    other = Grid(policies=("idle",), sizes=(4,), seeds=(0,), options=EpisodeOptions(episode_seconds=1.0))
    with pytest.raises(ValueError, match="--force"):
        run_grid(other, tmp_path, workers=1, progress=False)
    report = run_grid(other, tmp_path, workers=1, progress=False, force=True)
    assert len(report.ran) == 1 and report.rows[0]["sim_seconds"] == pytest.approx(1.0)


def test_row_records_collisions_settle_time_and_tracking():
    options = EpisodeOptions(episode_seconds=3.0)
    random_row = run_cell(Cell("random", "aggregate", None, 12, 0, "pointmass"), options)
    idle_row = run_cell(Cell("idle", "aggregate", None, 12, 0, "pointmass"), options)
    track_row = run_cell(Cell("shepherding", "track", None, 10, 0, "pointmass"), options)
    assert idle_row["lost"] == 0 and idle_row["success"] == 1 and idle_row["settle_time"] == 0.0
    assert idle_row["min_distance_episode"] == pytest.approx(idle_row["min_distance"])  # nobody moves
    assert idle_row["m2"] > 0 and math.isnan(idle_row["tracking_error"])
    assert random_row["return"] < idle_row["return"]
    # 3 s of uniform random accelerations lose nobody (seed 0: no collision either)
    assert random_row["lost"] == random_row["collisions"] == 0 and random_row["alive"] == 12
    assert 0.0 < track_row["tracking_error"] < 10.0 and track_row["steps"] == 150


def test_video_of_a_cell(tmp_path):
    from herdsim.envs.render.video import read_video

    path = tmp_path / "cell.mp4"
    row = run_cell(Cell("shepherding", "aggregate", None, 6, 0, "pointmass"),
                   EpisodeOptions(episode_seconds=2.0), video=path, video_fps=25.0)
    frames, fps = read_video(path)
    assert fps == pytest.approx(25.0) and frames.shape[0] == 51 and row["steps"] == 100  # t = 0 … 2 s


def test_config_file_and_flags(tmp_path):
    config = tmp_path / "bench.toml"
    config.write_text('[bench]\npolicies = ["shepherding", "random"]\nsizes = [10, 20]\nseeds = "0-2"\n'
                      'scenarios = ["default", "case2"]\nepisode_seconds = 5.0\nworkers = 1\n')
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    grid, settings = bench_cli.resolve(parser.parse_args(["--config", str(config), "--sizes", "30"]))
    assert grid.policies == ("shepherding", "random") and grid.sizes == (30,) and grid.seeds == (0, 1, 2)
    assert grid.scenarios == (None, "case2") and grid.options.episode_seconds == 5.0
    assert settings["workers"] == 1 and len(grid.cells()) == 2 * 2 * 3
    assert "--seeds 0-2" in bench_cli.command_line(grid, settings)
    assert parse_seeds([0, "3-5", "9"]) == [0, 3, 4, 5, 9]
    with pytest.raises(ValueError, match="unknown grid option"):
        Grid.from_mapping({"policy": ["shepherding"]})
    with pytest.raises(ValueError, match="unknown policy"):
        Grid(policies=("nope",))
    cell = Cell("ppo", "aggregate", None, 20, 0, "pointmass")
    assert bench_cli.matches(cell, "policy=ppo,n=20") and not bench_cli.matches(cell, "seed=1")


def test_mean_interval():
    mean, half, count = mean_interval([1.0, 2.0, 3.0, math.nan])
    assert (mean, count) == (2.0, 3) and half == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert mean_interval([5.0])[:2] == (5.0, pytest.approx(math.nan, nan_ok=True))


@pytest.mark.slow  # starts a local Ray cluster (about 15 s)
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (optional extra)")
def test_ray_runs_the_same_cells():
    import ray

    cells = [Cell("shepherding", "aggregate", None, 6, seed, "pointmass") for seed in (0, 1)]
    options = EpisodeOptions(episode_seconds=1.0)
    try:
        rows = list(execute(cells, options, ray=True, ray_init={"num_cpus": 1, "include_dashboard": False}))
    finally:
        ray.shutdown()
    local = {row["key"]: row for row in execute(cells, options, workers=1)}
    assert len(rows) == 2
    for row in rows:
        assert row["m2"] == local[row["key"]]["m2"] and row["return"] == local[row["key"]]["return"]


def test_packet_loss_sweep_degrades_the_negotiation_and_draws_curves(tmp_path):
    """Issue 6 through the harness: a lossy radio is one more grid axis with its own rows and curves."""
    # four seeds: on some starts (seeds 0, 1) the error is set by the consensus point's drift, not the radio
    grid = Grid(policies=("shepherding",), sizes=(10,), seeds=(0, 1, 2, 3), losses=(0.0, 0.6),
                options=EpisodeOptions(episode_seconds=6.0))
    report = run_grid(grid, tmp_path, workers=1, progress=False)
    keys = sorted(report.ran)
    assert len(keys) == 8 and sum("|loss=0.6" in k for k in keys) == 4
    board = leaderboard(report.rows, grid)
    assert [(e["loss"], e["seeds"]) for e in board] == [(0.0, 4), (0.6, 4)]
    ideal, lossy = board
    assert lossy["negotiation_pos_error"] > 1.2 * ideal["negotiation_pos_error"]  # the radio's losses show
    assert lossy["success_count"] == 4  # and the swarm still holds together
    assert "| n | loss | seeds |" in leaderboard_markdown(board).splitlines()[0]
    written = bench_cli.draw(board, tmp_path)
    assert any("degradation_aggregate_pointmass_default_n10.png" in w for w in written)
    assert (tmp_path / "degradation_aggregate_pointmass_default_n10.png").stat().st_size > 10_000


def test_lossy_radio_episode_is_seeded():
    from herdsim.controllers.comms import CommsParams, LossyNegotiator

    config = SwarmEnvConfig(n_drones=8, comms=CommsParams(loss=0.3), episode_seconds=1.0)
    runs = []
    for _ in range(2):
        core = SingleWorldCore(config)
        obs, _ = core.reset(np.random.default_rng(4))
        assert isinstance(core.negotiator, LossyNegotiator)
        for _ in range(10):
            obs = core.step(np.zeros((8, 2))).obs
        runs.append(obs)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_harness_builds_a_view_only_for_policies_that_read_it():
    """``reads_view``: a policy that declares it False gets ``view=None`` on every step (no state copied); one
    without the flag (any user's object) gets the env's ``SwarmView`` each step, of the current state."""
    from herdsim.controllers.policies import ShepherdingPolicy, SwarmView, reads_view

    class Recorder:
        name = "recorder"

        def __init__(self, flag: bool | None) -> None:
            if flag is not None:
                self.reads_view = flag
            self.views: list = []
            self.law = ShepherdingPolicy()

        def reset(self, view=None) -> None:
            pass

        def __call__(self, obs, view=None):
            self.views.append(view)
            return self.law(obs)

    for flag in (False, None):
        policy = Recorder(flag)
        row = run_cell(Cell("shepherding", "aggregate", None, 6, 0, "pointmass"), EpisodeOptions(episode_seconds=1.0),
                       policy=policy)
        assert len(policy.views) == row["steps"] == 50
        if flag is False:
            assert all(view is None for view in policy.views)
        else:
            assert all(isinstance(view, SwarmView) for view in policy.views)
            assert policy.views[-1].time == pytest.approx(49 * 0.02)  # the state the step acted on
    assert not reads_view(ShepherdingPolicy()) and reads_view(ShepherdingPolicy(from_state=True))
