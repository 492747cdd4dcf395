"""Score curves of training (issue 12, item 5): the saved actors of a run scored through the harness.

A run folder is built by hand from two known actors: one whose output is always zero (it acts as ``idle``,
so its score must be exactly 0 on every seed) and the shipped behaviour-cloning actor (which scores 0.99 on
20 seeds at n = 20). Episodes are shortened to 10 s (the task's are 30 s) to keep the test short; the
ordering does not depend on that.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from herdsim.controllers.learned import MLPActor, load_actor  # noqa: E402
from herdsim.envs.io import UserInputError  # noqa: E402
from herdsim.scripts import learning_curves  # noqa: E402
from herdsim.scripts.train import save_actor  # noqa: E402

SHIPPED_BC = Path(__file__).resolve().parents[1] / "assets" / "policies" / "bc_aggregate.pt"


def standing_still() -> MLPActor:
    """An actor whose action is always zero (``idle``'s)."""
    still = MLPActor(41, 2, (8,))
    with torch.no_grad():
        for layer in still.linear_layers:
            layer.weight.zero_()
            layer.bias.zero_()
    return still


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    still = standing_still()
    bc, _ = load_actor(SHIPPED_BC)
    save_actor(still, learning_curves.checkpoint_path(out, 1000), n_drones=20, agent_steps=1000, wall_s=1.5)
    save_actor(bc, learning_curves.checkpoint_path(out, 5000), n_drones=20, agent_steps=5000, wall_s=9.0)
    rows = learning_curves.score_checkpoints(out, seeds=(1000, 1001), episode_seconds=10.0, title="test")
    return out, rows


def test_saved_actors_are_scored_in_order_of_training(run):
    out, rows = run
    assert [r["agent_steps"] for r in rows] == [1000, 5000]
    assert [r["wall_s"] for r in rows] == [1.5, 9.0]
    assert all(r["seeds"] == 2 for r in rows)
    with open(out / "score_curve.csv", newline="") as fh:
        stored = list(csv.DictReader(fh))
    assert [float(r["score"]) for r in stored] == pytest.approx([r["score"] for r in rows])
    assert (out / "score_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_actor_that_does_nothing_scores_zero_and_the_cloned_scheme_near_one(run):
    _, rows = run
    still, bc = rows
    assert still["score"] == pytest.approx(0.0, abs=1e-9)  # its episodes are idle's, cost for cost
    assert bc["score"] > 0.8
    assert bc["m2"] < 0.7 * still["m2"]


def test_a_rerun_reads_the_stored_episodes(run):
    out, rows = run
    before = (out / "score_curve" / "results.csv").stat().st_mtime_ns
    again = learning_curves.score_checkpoints(out, seeds=(1000, 1001), episode_seconds=10.0, plot=False)
    assert (out / "score_curve" / "results.csv").stat().st_mtime_ns == before  # no episode ran again
    np.testing.assert_allclose([r["score"] for r in again], [r["score"] for r in rows])


def test_several_runs_share_one_figure(run, tmp_path):
    out, rows = run
    path = learning_curves.draw_score_curves({"folder": out, "rows": rows}, tmp_path / "both.png", "two runs")
    assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_folder_without_checkpoints_is_refused_with_the_fix(tmp_path):
    with pytest.raises(UserInputError, match=r"no checkpoints in .*--checkpoint-every"):
        learning_curves.score_checkpoints(tmp_path)


def test_a_new_run_in_the_same_folder_scores_only_its_own_actors(run, tmp_path):
    """Trainers clear the curve's files before they start: an old run's checkpoints, and the harness rows
    stored under their paths, would otherwise enter (or stand in for) the new run's scores."""
    _, rows = run
    path = learning_curves.checkpoint_path(tmp_path, 1000)
    save_actor(standing_still(), path, n_drones=20, agent_steps=1000, wall_s=1.0)
    save_actor(standing_still(), learning_curves.checkpoint_path(tmp_path, 2000), n_drones=20, agent_steps=2000,
               wall_s=2.0)
    old = learning_curves.score_checkpoints(tmp_path, seeds=(1000, 1001), episode_seconds=10.0, plot=False)
    assert [r["score"] for r in old] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert learning_curves.clear_curve(tmp_path) == 2
    assert not (tmp_path / "score_curve").exists() and not (tmp_path / "score_curve.csv").exists()
    bc, _ = load_actor(SHIPPED_BC)  # the new run's only actor, at the path the old idle-like one had
    save_actor(bc, path, n_drones=20, agent_steps=1000, wall_s=2.0)
    (new,) = learning_curves.score_checkpoints(tmp_path, seeds=(1000, 1001), episode_seconds=10.0, plot=False)
    assert new["score"] == pytest.approx(rows[1]["score"])  # the cloned scheme's own score, not the old 0


def test_saving_a_checkpoint_mid_run_leaves_the_trainers_random_stream_alone(tmp_path):
    """Exporting and loading an actor (as the trainers do every --checkpoint-every) draws nothing from torch's
    global generator, so a run saves its curve's checkpoints without changing what it trains."""
    torch.manual_seed(0)
    expected = torch.rand(4)
    torch.manual_seed(0)
    actor = MLPActor.for_weights(41, 2, (64, 64))
    path = save_actor(actor, tmp_path / "a.pt", agent_steps=1)
    load_actor(path)
    assert torch.equal(torch.rand(4), expected)
