"""The imitation baseline: a smoke DAgger run (finite losses, an exact weights-only checkpoint, harness
evaluation), the ``herdsim train --algorithm bc`` entry point, and the shipped ``bc`` checkpoint."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from herdsim.controllers.learned import load_policy, shipped_path  # noqa: E402
from herdsim.controllers.policies import shepherding_policy  # noqa: E402
from herdsim.envs.core import SwarmCore  # noqa: E402
from herdsim.scripts.bench.episode import run_cell  # noqa: E402
from herdsim.scripts.bench.grid import Cell, EpisodeOptions  # noqa: E402
from herdsim.scripts.cli import main  # noqa: E402
from herdsim.scripts.imitation import Args, rollout, score_curve, train  # noqa: E402

TINY = dict(n_drones=4, worlds=2, episode_seconds=1.0, iterations=2, updates=20, batch_size=256, eval_seeds=2)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    args = Args(**TINY, out=str(tmp_path_factory.mktemp("bc")))
    return args, train(args)


def test_smoke_run_logs_finite_losses_and_metadata(smoke):
    args, trained = smoke
    with open(f"{args.out}/progress.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["iteration"]) for r in rows] == [0, 1]
    for r in rows:
        assert math.isfinite(float(r["train_loss"])) and math.isfinite(float(r["onpolicy_loss"]))
        assert math.isfinite(float(r["m2"]))
    # round 0 is the expert alone over 1 s (50 steps) of 2 worlds × 4 drones; round 1 adds as many again
    assert int(rows[0]["agent_steps"]) <= 2 * 4 * 50 < int(rows[1]["agent_steps"])
    assert int(rows[1]["samples"]) > int(rows[0]["samples"]) > 0
    meta = json.loads(Path(args.out, "policy.json").read_text())
    assert meta["algorithm"] == "bc" and meta["seed"] == 0 and meta["iterations"] == 2
    assert meta["agent_steps"] == int(rows[1]["agent_steps"]) and meta["wall_s"] > 0
    assert meta["command"].startswith("herdsim train --algorithm bc")
    assert meta == json.loads(json.dumps(trained.meta))  # the file is what train returned
    assert Path(args.out, "learning_curve.png").stat().st_size > 0


def test_checkpoint_reloads_and_reproduces_actions_bit_for_bit(smoke):
    args, trained = smoke
    core = SwarmCore(args.config(), n_worlds=3)
    obs, _ = core.reset([np.random.default_rng(s) for s in (7, 8, 9)])
    obs = obs.reshape(-1, obs.shape[-1])
    with torch.no_grad():
        expected = trained.actor(torch.from_numpy(obs)).numpy()
    policy = load_policy(f"{args.out}/policy.pt")
    assert np.array_equal(policy(obs), expected)
    assert policy.info["algorithm"] == "bc"


def test_smoke_checkpoint_runs_in_the_harness(smoke):
    args, _ = smoke
    row = run_cell(Cell(f"learned:{args.out}/policy.pt", "aggregate", None, 4, 3, "pointmass"),
                   EpisodeOptions(episode_seconds=1.0))
    assert row["steps"] == 50 and math.isfinite(row["m2"])


def test_score_curve_scores_every_round_through_the_harness(smoke):
    args, trained = smoke
    at_the_end = trained.meta["score_curve"]  # train() scored each round on three held-out seeds
    assert [r["agent_steps"] for r in at_the_end] == [int(p["agent_steps"]) for p in trained.progress]
    assert all(math.isfinite(r["score"]) for r in at_the_end)
    rows = score_curve(args.out, seeds=(0,), plot=False)
    assert [r["iteration"] for r in rows] == [0, 1] and all(math.isfinite(r["score"]) for r in rows)
    with open(f"{args.out}/progress.csv", newline="") as fh:
        assert [float(r["score"]) for r in csv.DictReader(fh)] == [r["score"] for r in rows]


def test_herdsim_train_algorithm_bc_is_the_entry_point(tmp_path, capsys):
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in TINY.items() if k not in ("iterations", "eval_seeds")]
    argv = ["train", "--algorithm", "bc", "--iterations", "1", "--eval-seeds", "0", *flags, "--out", str(tmp_path)]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["checkpoint"] == str(tmp_path / "policy.pt") and math.isfinite(printed["final"]["train_loss"])
    assert main(["train", "--algorithm", "bc", "--n-steps", "8"]) == 2  # a PPO-only flag: refused in one line
    assert "not a setting of --algorithm bc" in capsys.readouterr().err


def test_expert_rollout_labels_are_the_scripted_law_on_the_observation():
    args = Args(**TINY)
    core = SwarmCore(args.config(), n_worlds=2)
    expert = shepherding_policy(core.config.spec)
    batch = rollout(core, expert, None, np.ones(2, dtype=bool), [0, 1], stride=10)
    assert batch.obs.shape == (2 * 4 * 5, 41)  # 50 steps kept every 10th, 4 live drones, 2 worlds
    assert np.array_equal(batch.expert, np.clip(expert(batch.obs), core.action_low, core.action_high))


@pytest.fixture
def one_torch_thread():
    """Per-step inference of a small MLP on a loaded 2-core machine: more threads only contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_shipped_bc_checkpoint_beats_idle_on_swarm_radius(one_torch_thread):
    """On 4 seeds of a 5 s, n = 10 episode the shipped actor shrinks the swarm radius M2 to at most 60 % of
    idle's on every seed (idle keeps the start spread; measured 0.32-0.43), with no collision."""
    path = shipped_path("bc")
    assert path.exists() and path.stat().st_size < 500_000
    meta = json.loads(path.with_suffix(".json").read_text())
    for key in ("algorithm", "command", "seed", "wall_s", "agent_steps", "hardware"):
        assert key in meta, key
    options = EpisodeOptions(episode_seconds=5.0)
    for seed in (2000, 2001, 2002, 2003):
        bc = run_cell(Cell("bc", "aggregate", None, 10, seed, "pointmass"), options)
        idle = run_cell(Cell("idle", "aggregate", None, 10, seed, "pointmass"), options)
        assert bc["collisions"] == 0 and bc["components"] == 1
        assert bc["m2"] <= 0.6 * idle["m2"], (seed, bc["m2"], idle["m2"])
