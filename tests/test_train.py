"""The learned baseline: a smoke PPO run (finite losses, an exact weights-only export, harness evaluation),
the training wrapper's episode semantics, and the shipped checkpoint."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
torch = pytest.importorskip("torch")

from herdsim.controllers.learned import (  # noqa: E402
    FORMAT,
    MLPActor,
    load_actor,
    load_policy,
    shipped_path,
)
from herdsim.envs.benchmark.tasks import RewardParams, TerminationParams  # noqa: E402
from herdsim.envs.core import SingleWorldCore  # noqa: E402
from herdsim.envs.pettingzoo_env import HerdParallelEnv  # noqa: E402
from herdsim.envs.swarm_env import SwarmEnvConfig  # noqa: E402
from herdsim.scripts.bench.episode import run_cell  # noqa: E402
from herdsim.scripts.bench.grid import Cell, EpisodeOptions  # noqa: E402
from herdsim.scripts.train import (  # noqa: E402
    Args,
    TeamEpisode,
    command_line,
    make_vec_env,
    save_actor,
    train,
    training_rewards,
)


def read_csv(path: str) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    args = Args(total_steps=4096, sizes=(4, 8), agents=8, n_steps=128, batch_size=256, n_epochs=2,
                episode_seconds=2.0, checkpoint_every=2048, eval_seeds=2, eval_sizes=(6,), out=str(out))
    start = time.perf_counter()
    trained = train(args)
    trained.meta["outer_wall_s"] = time.perf_counter() - start
    return args, trained


def test_smoke_training_logs_finite_losses(smoke):
    args, trained = smoke
    rows = read_csv(f"{args.out}/progress.csv")
    assert len(rows) == 4096 // (8 * 128)  # one row per update
    updated = [r for r in rows if r["train/value_loss"]]
    assert len(updated) >= 3
    for key in ("train/value_loss", "train/policy_gradient_loss", "train/entropy_loss", "train/approx_kl"):
        assert all(math.isfinite(float(r[key])) for r in updated), key
    episodes = read_csv(f"{args.out}/episodes.csv")
    assert episodes and all(math.isfinite(float(e["return"])) for e in episodes)
    assert {int(e["n"]) for e in episodes} == {4, 8}  # both curriculum stages ran
    meta = trained.meta
    assert meta["agent_steps"] == 4096 and meta["seed"] == 0
    # the training's own wall time: part of the time the whole call took (which adds the set-up, the export
    # and the evaluation), and not a token value (4096 agent-steps take well over a millisecond)
    assert 1e-3 < meta["wall_s"] <= meta["outer_wall_s"]
    assert "cores" in meta["hardware"]
    assert meta["stages"] == [{"n": 4, "copies": 2, "until_agent_steps": 2048},
                              {"n": 8, "copies": 1, "until_agent_steps": 4096}]
    assert meta["command"] == command_line(args) and "--total-steps 4096" in meta["command"]


def test_checkpoint_reloads_and_acts_as_the_sb3_policy(smoke):
    args, trained = smoke
    path = f"{args.out}/policy.pt"
    policy = load_policy(path)
    core = SingleWorldCore(SwarmEnvConfig(n_drones=8))
    obs, _ = core.reset(np.random.default_rng(5))
    for _ in range(20):  # a few states with moving neighbours
        obs = core.step(policy(obs)).obs
    expected, _ = trained.model.predict(trained.vec_normalize.normalize_obs(obs), deterministic=True)
    ours = np.clip(policy(obs), core.action_low, core.action_high)
    np.testing.assert_allclose(ours, expected, rtol=1e-5, atol=1e-5)
    again = load_policy(path)
    np.testing.assert_array_equal(again(obs), policy(obs))
    # inputs constant on point masses (vertical velocity, altitude error) are cut off, so that the MuJoCo
    # backend's small altitude errors do not reach the network through a near-zero training variance
    layout = core.layout
    lifted = obs.copy()
    lifted[:, layout.slices["altitude_error"]] = 0.3
    lifted[:, layout.slices["velocity"].start + 2] = -0.2  # vz
    np.testing.assert_array_equal(policy(lifted), policy(obs))
    assert float(policy.actor.obs_var[layout.slices["altitude_error"]][0]) == 1.0
    meta = json.loads(Path(f"{args.out}/policy.json").read_text())
    assert meta["checkpoint"] == path and meta["parameters"] == policy.actor.n_parameters() < 20_000


def test_learned_policy_runs_through_the_harness(smoke):
    args, trained = smoke
    row = run_cell(Cell(f"learned:{args.out}/policy.pt", "aggregate", None, 6, 0, "pointmass"),
                   EpisodeOptions(episode_seconds=1.0))
    assert row["steps"] == 50 and math.isfinite(row["return"])
    evaluation = trained.meta["evaluation"]
    assert [(e["policy"], e["n"], e["seeds"]) for e in evaluation] == [
        (f"learned:{args.out}/policy.pt", 6, 2), ("shepherding", 6, 2), ("idle", 6, 2)]
    assert [e["score"] for e in evaluation[1:]] == [1.0, 0.0]  # the references score 1 and 0 by definition


def test_score_curve_scores_every_checkpoint_up_to_the_final_actor(smoke):
    args, trained = smoke
    curve = trained.meta["score_curve"]
    assert [row["agent_steps"] for row in curve] == [2048, 4096]  # every --checkpoint-every, the last = final
    assert all(np.isfinite(row["score"]) and row["wall_s"] > 0 for row in curve)
    assert len(read_csv(f"{args.out}/score_curve.csv")) == len(curve)


def test_checkpoints_never_unpickle_objects(tmp_path):
    actor = MLPActor(41, 2, (8,))
    save_actor(actor, tmp_path / "ok.pt", note="plain values only")
    loaded, info = load_actor(tmp_path / "ok.pt")
    assert info == {"note": "plain values only"} and loaded.hidden == [8]
    torch.save({"format": FORMAT, "payload": np.random.default_rng(0)}, tmp_path / "object.pt")  # an object
    with pytest.raises(ValueError, match="weights-only"):
        load_actor(tmp_path / "object.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a herdsim actor checkpoint"):
        load_actor(tmp_path / "other.pt")


def test_squashed_actor_stays_in_its_box_and_round_trips(tmp_path):
    box = ([-4.0, -1.0], [4.0, 3.0])
    actor = MLPActor(41, 2, (8,), action_box=box)
    with torch.no_grad():
        actor.linear_layers[-1].weight.mul_(1e3)  # saturate: the outputs press against the box
    obs = torch.from_numpy(np.random.default_rng(1).normal(scale=5.0, size=(500, 41)).astype(np.float32))
    with torch.no_grad():
        act = actor(obs).numpy()
        raw = actor.net(actor.normalise(obs)).numpy()
    low, high = (np.array(b, dtype=np.float32) for b in box)
    assert ((act >= low) & (act <= high)).all()
    assert (act.min(axis=0) < low + 0.1).all() and (act.max(axis=0) > high - 0.1).all()  # reaches both ends
    np.testing.assert_allclose(act, (high + low) / 2 + (high - low) / 2 * np.tanh(raw), rtol=1e-6, atol=1e-6)
    save_actor(actor, tmp_path / "box.pt")
    loaded, _ = load_actor(tmp_path / "box.pt")
    assert loaded.action_box == ([-4.0, -1.0], [4.0, 3.0])
    np.testing.assert_array_equal(load_policy(tmp_path / "box.pt")(obs.numpy()), act)


@pytest.mark.parametrize("box, match", [
    (([-1.0], [1.0]), "needs 2 values"), (([1.0, 0.0], [0.0, 1.0]), "low < high"),
    (([0.0, float("nan")], [1.0, 1.0]), "finite"), (3.0, "must be \\(low, high\\)")])
def test_actor_refuses_a_bad_action_box(box, match):
    with pytest.raises(ValueError, match=match):
        MLPActor(41, 2, (8,), action_box=box)


def test_alive_bonus_keeps_every_live_step_reward_non_negative():
    """``--alive-bonus 4.1`` (the penalty weights' sum): random drones, which collide and leave, never earn a
    negative step reward while they live on; with the default bonus of 1 they do (so the check can fail)."""
    rng = np.random.default_rng(0)

    def rewards(alive_bonus):
        args = Args(sizes=(10,), agents=20, episode_seconds=4.0, alive_bonus=alive_bonus)
        vec = make_vec_env(10, 2, [0, 1], args)
        vec.reset()
        live, lost = [], 0
        for _ in range(200):
            _, reward, done, _ = vec.step(rng.uniform(-4.0, 4.0, (20, 2)).astype(np.float32))
            done = np.asarray(done, dtype=bool)
            live.append(reward[~done])
            lost += int(done.sum())
        vec.close()
        return np.concatenate(live), lost

    boosted, lost = rewards(4.1)
    assert lost > 0  # drones did leave (their last step is the penalised one, left out above)
    assert boosted.min() >= -1e-9
    default, _ = rewards(None)
    assert default.min() < -0.5
    with pytest.raises(ValueError, match="alive_bonus"):
        Args(alive_bonus=-1.0)


def test_reward_flags_set_the_training_reward_weights():
    assert training_rewards(Args()) == {}
    rewards = training_rewards(Args(alive_bonus=4.6, drift_weight=0.5, speed_scale=20.0))["rewards"]
    assert (rewards.alive, rewards.drift, rewards.speed_scale) == (4.6, 0.5, 20.0)
    assert rewards.cohesion == RewardParams().cohesion  # the others keep their defaults
    with pytest.raises(ValueError, match="drift_weight"):
        Args(drift_weight=-0.5)
    with pytest.raises(ValueError, match="speed_scale"):
        Args(speed_scale=0.0)


def test_team_episode_ends_for_everyone_on_a_loss_and_passes_the_env_reward():
    # a collision distance above the start spacing: drones collide on the first step
    close = TeamEpisode(HerdParallelEnv(n_drones=6, termination=TerminationParams(collision_distance=4.5)),
                        team=True)
    close.reset(seed=0)
    _, rewards, terms, truncs, infos = close.step({a: np.zeros(2, np.float32) for a in close.possible_agents})
    assert all(terms.values()) and not any(truncs.values()) and close.agents == []
    summary = infos["drone_0"]["herd_episode"]
    assert summary["lost"] >= 2 and summary["n"] == 6 and summary["seconds"] == pytest.approx(0.02)
    assert min(rewards.values()) < -10  # the lost drones pay the termination penalty (and get no alive bonus)
    short = TeamEpisode(HerdParallelEnv(n_drones=6, episode_seconds=0.1), team=True)
    short.reset(seed=0)
    raw = HerdParallelEnv(n_drones=6, episode_seconds=0.1)
    raw.reset(seed=0)
    zero = {a: np.zeros(2, np.float32) for a in short.possible_agents}
    for _ in range(5):
        _, rewards, terms, truncs, infos = short.step(zero)
        _, raw_rewards, *_ = raw.step(zero)
        assert rewards == pytest.approx(raw_rewards)
    assert all(truncs.values()) and not any(terms.values())
    assert all(infos[a]["TimeLimit.truncated"] for a in infos)
    assert infos["drone_0"]["herd_episode"]["lost"] == 0


def test_shipped_checkpoint_keeps_twenty_drones_together():
    path = shipped_path("ppo")
    assert path.exists(), f"the shipped checkpoint {path} is missing (herdsim train writes it; it ships in assets/)"
    assert path.stat().st_size < 3_000_000
    meta = json.loads(path.with_suffix(".json").read_text())
    for key in ("command", "seed", "wall_s", "hardware", "agent_steps", "evaluation"):
        assert key in meta, key
    row = run_cell(Cell("ppo", "aggregate", None, 20, 1000, "pointmass"), EpisodeOptions())
    assert row["success"] == 1 and row["collisions"] == 0 and row["sim_seconds"] == pytest.approx(30.0)


def test_anchored_target_flag_trains_on_the_anchored_aggregate_task():
    from herdsim.envs.benchmark.tasks import AggregateTask

    config = training_rewards(Args(anchored_target=True))
    assert config == {"task_params": AggregateTask(anchored=True)}
    assert SwarmEnvConfig(task="aggregate", **config).task_object.anchored
    assert not SwarmEnvConfig(task="aggregate", **training_rewards(Args())).task_object.anchored
