"""The paper's flight study in MuJoCo (§5.3, Fig. 5): the 50-drone mission and the `herdsim fly` command."""

import json

import numpy as np
import pytest

from herdsim.envs.flight import FlightMission, MissionConfig
from herdsim.scripts.cli import main


@pytest.fixture(scope="module")
def mission_log():
    mission = FlightMission(MissionConfig(n_drones=50, seconds=120.0))
    return mission, mission.run()


def test_every_drone_reaches_and_holds_the_flight_altitude(mission_log):
    _, log = mission_log
    s = log.summary
    assert s["altitude_min_after_climb"] >= 19.5
    assert s["altitude_max_after_climb"] <= 20.5
    assert s["crashed"] == 0


def test_swarm_stays_one_component_without_collisions(mission_log):
    mission, log = mission_log
    s = log.summary
    assert s["components_max_after_climb"] == 1
    assert s["collisions"] == 0
    assert s["min_distance_3d_after_climb"] > mission.config.collision_distance


def test_swarm_aggregates_compactly(mission_log):
    mission, log = mission_log
    t = np.array(log.times)
    m2 = log.series("m2")
    assert m2[t >= mission.track_start - 1].max() < 0.5 * m2[0]  # from a ~22 m spread to a tight disc
    assert log.summary["m1_final"] < 0.1


def test_swarm_tracks_the_moving_reference(mission_log):
    _, log = mission_log
    assert log.summary["polarisation_min_tracking"] > 0.95
    assert log.summary["tracking_error_max"] < 2.0


def test_take_off_in_batches_ramps_each_batch_in_turn():
    cfg = MissionConfig(n_drones=3, batches=3, batch_interval=2.0, climb_speed=2.0, altitude=20.0)
    task = cfg.task()  # the flight's timeline is the core's MissionTask
    episode = task.episode(np.random.default_rng(0), n=3, scenario=None, r_s=8.4, altitude=20.0, ground=0.0)
    z = task.altitude_reference(3.0, episode, 20.0)
    np.testing.assert_allclose(z, [6.0, 2.0, 0.0])
    assert np.all(task.altitude_reference(60.0, episode, 20.0) == 20.0)


@pytest.mark.parametrize(("kwargs", "field"), [({"n_drones": 1}, "n_drones"), ({"controller": "boids"}, "controller"),
                                               ({"flight": "loop"}, "flight"), ({"altitude": -3.0}, "altitude")])
def test_invalid_mission_configuration_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"MissionConfig.{field}"):
        MissionConfig(**kwargs)


def test_fly_command_writes_metrics_plots_and_a_decodable_video(tmp_path):
    from herdsim.envs.render.video import read_video

    video = tmp_path / "swarm.mp4"
    code = main(["fly", "--drones", "8", "--flight", "aggregate", "--seconds", "2", "--out", str(tmp_path),
                 "--video", str(video), "--fps", "10", "--width", "320", "--height", "240"])
    assert code == 0
    frames, fps = read_video(video)
    assert frames.shape == (20, 240, 320, 3) and fps == pytest.approx(10)
    assert frames[-1].std() > 5.0  # a rendered scene, not a blank frame
    summary = json.loads((tmp_path / "summary.json").read_text())["summary"]
    assert summary["n_drones"] == 8 and summary["crashed"] == 0
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("time,phase,m1") and len(rows) == 1 + 21  # header + one row per 0.1 s
    assert not (tmp_path / "metrics.csv.partial").exists()
    for name in ("flight_topview.png", "flight_metrics.png", "flight_altitude.png", "trajectory.npz"):
        assert (tmp_path / name).stat().st_size > 0


def test_fly_command_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main(["fly", "--drones", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "n_drones" in err[0]
