"""A user's start positions through the one documented path (``SwarmEnvConfig.positions``,
``herdsim.envs.benchmark.layouts.load_positions``): ``herdsim fly --positions FILE`` and the env; the flight on the core
(negotiation first until the estimates agree, its duration reported)."""

import json

import numpy as np
import pytest

from herdsim.envs.benchmark.layouts import load_positions
from herdsim.envs.flight import FlightMission, MissionConfig
from herdsim.envs.pettingzoo_env import parallel_env
from herdsim.envs.swarm_env import SwarmEnvConfig
from herdsim.scripts.cli import main

GRID = 4.0 * np.column_stack([np.arange(6) % 3, np.arange(6) // 3]) + np.array([10.0, -5.0])
"""Six drones on a 4 m grid (connected at r_s = 8.4 m), away from the origin."""


def test_fly_starts_from_a_csv_file(tmp_path):
    path = tmp_path / "start.csv"
    path.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in GRID) + "\n", encoding="utf-8")
    out = tmp_path / "out"
    assert main(["fly", "--positions", str(path), "--flight", "aggregate", "--seconds", "1", "--out", str(out),
                 "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())["summary"]
    assert summary["n_drones"] == 6 and summary["crashed"] == 0 and summary["collisions"] == 0
    first = np.load(out / "trajectory.npz")["positions"][0]
    np.testing.assert_allclose(first[:, :2], GRID, atol=1e-9)  # hovering where the file says
    np.testing.assert_allclose(first[:, 2], 20.0, atol=1e-9)


def test_fly_mission_from_an_npy_file_with_heights(tmp_path):
    """An n×3 file: x, y are the start; the mission takes off from the ground (z is not used)."""
    path = tmp_path / "start.npy"
    np.save(path, np.column_stack([GRID, np.full(6, 7.0)]))
    out = tmp_path / "out"
    assert main(["fly", "--positions", str(path), "--drones", "6", "--seconds", "0.5", "--out", str(out),
                 "--no-plots"]) == 0
    first = np.load(out / "trajectory.npz")["positions"][0]
    np.testing.assert_allclose(first[:, :2], GRID, atol=1e-9)
    assert np.all(first[:, 2] < 0.5)  # on the ground


@pytest.mark.parametrize(("name", "content", "problem"), [
    ("start.txt", "0,0\n4,0\n", "unknown type '.txt'"),
    ("start.csv", "0,0\n4\n", "different numbers of columns"),
    ("start.csv", "0,0\nfour,0\n", "line 2 'four,0' is not a row of numbers"),
    ("start.csv", "0,0,0,0\n4,0,0,0\n", "shape (2, 4)"),
    ("start.csv", "0,0\n4,nan\n", "row 1 is not finite"),
    ("start.csv", "", "holds no rows"),
    ("start.csv", "0,0\n0.3,0\n", "drones 0 and 1 start 0.3 apart"),
    ("start.npy", b"not an npy file", "cannot be read as .npy"),
])
def test_broken_positions_file_is_one_line_naming_it(tmp_path, capsys, name, content, problem):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["fly", "--positions", str(path), "--seconds", "1", "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and problem in err[0], err
    assert not out.exists() or not any(out.iterdir())  # nothing flown, nothing written


def test_positions_count_must_match_drones_and_file_must_exist(tmp_path, capsys):
    path = tmp_path / "start.csv"
    path.write_text("\n".join(f"{x},{y}" for x, y in GRID), encoding="utf-8")
    assert main(["fly", "--positions", str(path), "--drones", "8", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "6 start positions but --drones is 8" in err[0]
    missing = tmp_path / "missing.csv"
    assert main(["fly", "--positions", str(missing), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0] and "not found" in err[0]


def test_load_positions_reads_both_formats(tmp_path):
    np.save(tmp_path / "a.npy", GRID)
    (tmp_path / "b.csv").write_text("# a comment\n" + "\n".join(f"{x}, {y}, 1.0" for x, y in GRID), encoding="utf-8")
    np.testing.assert_array_equal(load_positions(tmp_path / "a.npy"), GRID)
    np.testing.assert_array_equal(load_positions(tmp_path / "b.csv"), np.column_stack([GRID, np.ones(6)]))


def test_env_starts_every_episode_at_the_given_positions():
    penv = parallel_env(n_drones=6, positions=GRID)
    for seed in (0, 1):
        penv.reset(seed=seed)
        np.testing.assert_array_equal(penv.core.batch.positions[0, :, :2], GRID)
    with pytest.raises(ValueError, match=r"SwarmEnvConfig.positions has shape \(6, 2\): it must be \(5, 2\)"):
        SwarmEnvConfig(n_drones=5, positions=GRID)
    with pytest.raises(ValueError, match=r"positions and SwarmEnvConfig\.scenario"):
        SwarmEnvConfig(n_drones=6, positions=GRID, scenario="case1")


def test_negotiation_first_runs_until_agreement_and_reports_how_long():
    """A long thin line of 12 drones 6 m apart: the estimates need far longer than on a compact start; the
    phase runs until they agree within the tolerance (capped at 600 s, not a fixed 30 s), and says how long."""
    line = np.column_stack([6.0 * np.arange(12), np.zeros(12)])
    mission = FlightMission(MissionConfig(n_drones=12, flight="aggregate", seconds=0.1, positions=line))
    log = mission.run()
    init = log.summary["negotiation_init_s"]
    assert log.summary["negotiation_init_agreed"] and 30.0 < init < mission.env_config.negotiation.init_time  # 32.5 s
    # (the former fixed cap of 30 s cut this one short)
    p_hat = mission.core.negotiator.centre.p_hat
    assert np.linalg.norm(np.ptp(p_hat, axis=0)) < 0.1  # agreed (0.05 m at the end of the phase)
    grid = 3.0 * np.column_stack([np.arange(12) % 4, np.arange(12) // 4])
    compact = FlightMission(MissionConfig(n_drones=12, flight="aggregate", seconds=0.1, positions=grid))
    assert compact.run().summary["negotiation_init_s"] < init
