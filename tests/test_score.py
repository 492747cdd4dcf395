"""The normalised score (0 = idle, 1 = shepherding on the same cell) orders known policies, the bench carries
it, and the reward pulls the swarm together until it is compact.

The episodes are shortened to keep the file fast: n = 10 drones for 8 s (the default is 30 s, 60 s for
``track``), three seeds; the scheme gathers an n = 10 swarm in about 5 s, so the gathering, where the
policies differ, is most of each episode.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from herdsim.controllers.graph import metric_graph
from herdsim.controllers.policies import half_gain_shepherding_policy
from herdsim.envs.benchmark.score import (
    COST_TERMS,
    GAP_FLOOR,
    ScoreParams,
    cost_terms,
    normalised_score,
    weighted_cost,
)
from herdsim.envs.benchmark.tasks import REWARD_TERMS, RewardParams, StepContext, compact_radius, reward_terms
from herdsim.scripts.bench.execution import run_grid
from herdsim.scripts.bench.grid import ROW_FIELDS, Cell, EpisodeOptions, Grid
from herdsim.scripts.bench.leaderboard import leaderboard, leaderboard_markdown
from herdsim.scripts.bench.scoring import REFERENCE_FILE, ReferenceCache, score_episode

SHORT = EpisodeOptions(episode_seconds=8.0)  # shortened: see the module docstring
SEEDS = (0, 1, 2)
POLICIES = ("idle", "shepherding", "half_gain", "random")


@pytest.fixture(scope="module")
def rows():
    """Scored rows of idle, shepherding, the half-gain scheme and random on the same cells (one reference
    cache), by (task, policy), one per seed."""
    cache = ReferenceCache()
    out: dict[tuple[str, str], list[dict]] = {}
    for task in ("aggregate", "track"):
        for seed in SEEDS:
            for name in POLICIES:
                policy = half_gain_shepherding_policy() if name == "half_gain" else None  # the others by name
                cell = Cell(name, task, None, 10, seed, "pointmass")
                out.setdefault((task, name), []).append(score_episode(cell, SHORT, policy=policy, cache=cache))
    assert len(cache.rows) == 2 * 2 * len(SEEDS)  # each reference ran once, whatever scored against it
    return out


@pytest.mark.parametrize("task", ["aggregate", "track"])
def test_the_score_orders_known_policies(rows, task):
    """Idle 0 and shepherding 1 exactly; the scheme with halved gains strictly between on every seed; random
    below 0.5 on every seed."""
    scores = {key: np.array([row["score"] for row in value]) for key, value in rows.items()}
    assert (scores[task, "idle"] == 0.0).all()
    assert (scores[task, "shepherding"] == 1.0).all()
    half = scores[task, "half_gain"]
    # it gathers, but more slowly than the scheme (measured: 0.83-0.89 on aggregate, 0.81-0.92 on track)
    assert ((half > 0.05) & (half < 0.98)).all(), half
    assert (scores[task, "random"] < 0.5).all() and scores[task, "random"].mean() < 0.0  # worse than idle


def test_normalised_score_is_zero_at_idle_one_at_shepherding_and_floored():
    assert normalised_score(0.8, 0.8, 0.3) == 0.0
    assert normalised_score(0.3, 0.8, 0.3) == 1.0
    assert normalised_score(0.55, 0.8, 0.3) == pytest.approx(0.5)
    assert normalised_score(1.8, 0.8, 0.3) == pytest.approx(-2.0)  # unbounded below: worse than standing still
    # references closer than the floor: the denominator is the floor, the order by cost is kept
    assert normalised_score(0.49, 0.5, 0.49) == pytest.approx(0.01 / GAP_FLOOR)
    assert normalised_score(0.3, 0.5, 0.6) == pytest.approx(0.2 / GAP_FLOOR)  # the scheme worse than idle
    scores = normalised_score(np.array([0.8, 0.3, math.nan]), np.full(3, 0.8), np.full(3, 0.3))
    np.testing.assert_array_equal(scores, [0.0, 1.0, math.nan])


def test_cost_terms_have_their_documented_scales():
    base = dict(n=20, alive=20, lost=0, failed=0, m1_mean=0.0, m2_mean=0.0, components=1, separation_mean=0.0,
                tracking_error_mean=math.nan)
    radius = compact_radius(20, 3.0)  # 8.54 m
    assert weighted_cost(cost_terms("aggregate", **base)) == 0.0  # a perfect episode costs nothing
    terms = cost_terms("aggregate", **{**base, "m2_mean": radius, "m1_mean": 0.75})
    assert float(terms["compactness"]) == pytest.approx(0.5) and float(terms["uniformity"]) == pytest.approx(0.5)
    assert float(cost_terms("aggregate", **{**base, "m2_mean": 5 * radius})["compactness"]) == 1.0  # bounded
    lost = cost_terms("aggregate", **{**base, "lost": 3, "failed": 1})  # failures are not the policy's doing
    assert float(lost["losses"]) == pytest.approx(2 / 20)
    assert float(weighted_cost(lost)) == pytest.approx(ScoreParams().losses * 2 / 20)
    assert float(cost_terms("aggregate", **{**base, "components": 3})["fragmentation"]) == 1.0
    gone = cost_terms("aggregate", **{**base, "alive": 1, "m1_mean": math.nan, "m2_mean": math.nan,
                                      "components": math.nan})  # fewer than two left: the full costs
    assert [float(gone[k]) for k in ("compactness", "uniformity", "fragmentation")] == [1.0, 1.0, 1.0]
    track = cost_terms("track", **{**base, "tracking_error_mean": radius})
    assert float(track["tracking"]) == pytest.approx(0.5)
    assert float(cost_terms("aggregate", **{**base, "tracking_error_mean": radius})["tracking"]) == 0.0
    assert all(math.isnan(float(v)) for v in cost_terms("mission", **base).values())
    assert set(terms) == set(COST_TERMS)
    with pytest.raises(ValueError, match=r"ScoreParams\.losses"):
        ScoreParams(losses=-1.0)


def test_bench_rows_carry_the_score_and_references_run_once(tmp_path):
    options = EpisodeOptions(episode_seconds=2.0)  # shortened: only the bookkeeping is under test
    grid = Grid(policies=("random",), sizes=(6,), seeds=(0, 1), options=options)
    report = run_grid(grid, tmp_path, workers=1, progress=False)
    assert all(math.isfinite(row["score"]) and row["score"] < 0.5 for row in report.rows)
    for row in report.rows:
        assert row["score"] == normalised_score(row["cost"], row["idle_cost"], row["shepherding_cost"])
    with open(tmp_path / REFERENCE_FILE) as fh:
        references = [r["key"] for r in csv.DictReader(fh)]
    assert sorted(references) == sorted(f"{p}|aggregate|default|n=6|seed={s}|pointmass"
                                        for p in ("idle", "shepherding") for s in (0, 1))
    with open(tmp_path / "results.csv") as fh:
        stored = list(csv.DictReader(fh))
    assert list(stored[0]) == list(ROW_FIELDS) and all(math.isfinite(float(r["score"])) for r in stored)
    # a second policy on the same cells scores against the same references: none runs again
    wider = Grid(policies=("random", "olfati", "idle"), sizes=(6,), seeds=(0, 1), options=options)
    again = run_grid(wider, tmp_path, workers=1, progress=False)
    assert sorted(again.ran) == sorted(f"{p}|aggregate|default|n=6|seed={s}|pointmass"
                                       for p in ("olfati", "idle") for s in (0, 1))
    with open(tmp_path / REFERENCE_FILE) as fh:
        assert sorted(r["key"] for r in csv.DictReader(fh)) == sorted(references)
    assert all(math.isfinite(row["score"]) for row in again.rows)
    rows = {row["key"]: row for row in again.rows}
    assert rows["idle|aggregate|default|n=6|seed=0|pointmass"]["score"] == 0.0  # its own reference
    board = leaderboard(again.rows, wider)
    table = leaderboard_markdown(board)
    assert table.splitlines()[0].split(" | ")[6] == "score"  # beside the raw metrics
    olfati = next(e for e in board if e["policy"] == "olfati")
    assert olfati["seeds"] == 2 and math.isfinite(olfati["score"]) and olfati["score_ci"] > 0.0
    assert f"{olfati['score']:.2f} ± " in table or f"{olfati['score']:.1f} ± " in table


class RushAtTheCentre:
    """Every drone at full acceleration towards its negotiated centre (observation slice 4:6): they collide."""

    name = "rush"

    def reset(self, view=None) -> None:
        pass

    def __call__(self, obs: np.ndarray, view=None) -> np.ndarray:
        return np.clip(4.0 * obs[:, 4:6], -4.0, 4.0)


def test_a_swarm_that_destroys_itself_costs_the_most_not_nothing():
    """Below two drones the episode means are undefined (NaN); their terms cost their full weight, so the
    episode is scored (far below idle) instead of dropping out of the leaderboard's means."""
    params, destroyed = ScoreParams(), 0
    for seed in SEEDS:
        row = score_episode(Cell("rush", "aggregate", None, 6, seed, "pointmass"), SHORT,
                            policy=RushAtTheCentre())
        if row["alive"] >= 2:
            continue
        destroyed += 1
        assert math.isnan(row["m2_mean"])
        full = (params.compactness + params.uniformity + params.fragmentation + params.separation
                + params.losses * (row["lost"] - row["failed"]) / row["n"])
        assert row["cost"] == pytest.approx(full)
        assert row["score"] < -1.0
    assert destroyed >= 2, "rushing at the centre no longer destroys the swarm: the test covers nothing"


def test_result_files_from_before_the_score_still_load(tmp_path):
    options = EpisodeOptions(episode_seconds=1.0)
    grid = Grid(policies=("shepherding",), sizes=(4,), seeds=(0,), options=options)
    run_grid(grid, tmp_path, workers=1, progress=False)
    new = ("m2_mean", "m1_mean", "separation_mean", "cost", "idle_cost", "shepherding_cost", "score")
    path = tmp_path / "results.csv"
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    old = [name for name in ROW_FIELDS if name not in new]
    with open(path, "w", newline="") as fh:  # the format before the score
        writer = csv.DictWriter(fh, fieldnames=old)
        writer.writeheader()
        writer.writerows({name: row[name] for name in old} for row in rows)
    report = run_grid(grid, tmp_path, workers=1, progress=False)
    assert not report.ran and len(report.rows) == 1
    row = report.rows[0]
    assert all(math.isnan(row[name]) for name in new)  # no episode means recorded: no cost, no score
    with open(path) as fh:
        assert list(next(csv.reader(fh))) == list(ROW_FIELDS)  # upgraded in place


def _lattice(spacing: float) -> np.ndarray:
    """``(19, 2)`` a hexagonal patch of 19 drones (two rings) at ``spacing``."""
    q, r = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3))
    q, r = q.ravel(), r.ravel()
    keep = np.abs(q + r) <= 2
    q, r = q[keep], r[keep]
    return spacing * np.column_stack([q + 0.5 * r, r * math.sqrt(3) / 2])


def _team_terms(positions: np.ndarray, velocities: np.ndarray | None = None,
                params: RewardParams | None = None) -> dict[str, float]:
    n = positions.shape[0]
    graph = metric_graph(positions, 8.4)
    zero = np.zeros((n, 2))
    ctx = StepContext(positions, zero if velocities is None else velocities, zero, np.zeros(n), graph, graph,
                      np.ones(n, bool), np.ones(n, bool), np.zeros(n, bool), (positions.mean(axis=0), np.zeros(2)),
                      4.0)
    terms = reward_terms(ctx, params or RewardParams(), 8.4)
    return dict(zip(REWARD_TERMS, terms.mean(axis=1), strict=True))


def test_cohesion_keeps_pulling_until_the_swarm_is_compact():
    """Both lattices lie inside the compact radius (8.4 m for 19 drones), where the former cohesion term was
    already satisfied; now the tighter one is rewarded in proportion to its size."""
    tight, loose = _team_terms(_lattice(1.8)), _team_terms(_lattice(2.4))
    assert loose["cohesion"] < tight["cohesion"] < 0.0
    assert tight["cohesion"] == pytest.approx(loose["cohesion"] * 1.8 / 2.4)
    assert tight["separation"] == loose["separation"] == 0.0  # both above d_safe = 1.5 m
    assert tight["uniformity"] == pytest.approx(0.0, abs=1e-12)  # a perfect lattice is perfectly uniform
    jittered = _lattice(1.8) + np.random.default_rng(0).normal(0.0, 0.2, (19, 2))
    assert _team_terms(jittered)["uniformity"] < -0.01


def test_drift_charges_a_swarm_flying_away_together_not_one_gathering():
    """The aggregate target is the group's own centroid, so cohesion cannot see the whole swarm leaving; the
    drift term does: 1 m/s of common velocity costs half its weight (scale 2 m/s), 2 m/s or more the full
    weight, while drones converging on the centroid at up to 2 m/s (v̄ = 0) pay nothing."""
    layout = _lattice(1.8)
    weight = 0.5  # herdsim train --drift-weight 0.5 (the default is 0: off)
    params = RewardParams(drift=weight)
    inward = -layout / np.maximum(np.linalg.norm(layout, axis=1, keepdims=True), 1e-9)  # unit vectors to the centre
    inward[np.linalg.norm(layout, axis=1) < 1e-9] = 0.0
    gathering = _team_terms(layout, 2.0 * (inward - inward.mean(axis=0)), params)
    assert gathering["drift"] == pytest.approx(0.0, abs=1e-12)
    assert gathering["alignment"] < -0.01  # the per-drone velocity term still sees the motion
    for speed, cost in ((1.0, 0.5 * weight), (2.0, weight), (13.0, weight)):
        away = _team_terms(layout, np.tile([speed * 0.6, speed * 0.8], (len(layout), 1)), params)
        assert away["drift"] == pytest.approx(-cost)
        assert away["cohesion"] == gathering["cohesion"]  # the group's centroid moves with it: cohesion is blind
    assert _team_terms(layout, np.tile([1.2, 1.6], (len(layout), 1)))["drift"] == 0.0  # off by default


def test_standing_still_is_clearly_worse_than_aggregating(rows):
    """Mean per-step reward (team mean) over the seeds: the scheme well above idle, and the four policies in
    the score's order (measured on these cells: shepherding −0.40, half gains −0.43, idle −0.59, random
    −0.91)."""
    per_step = {name: np.mean([row["return"] / row["steps"] for row in rows["aggregate", name]])
                for name in POLICIES}
    assert per_step["shepherding"] > 0.7 * per_step["idle"]  # rewards are penalties: 30 % less or better
    assert per_step["shepherding"] > per_step["half_gain"] > per_step["idle"] > per_step["random"] + 0.2


def test_an_anchored_aggregate_target_charges_a_swarm_that_flies_away_together():
    """``AggregateTask(anchored=True)`` (``herdsim train --anchored-target``) holds the cohesion centre at the
    initial centroid: a swarm carried off as a group pays more cohesion the farther it goes, up to the full
    weight beyond 2R (R = 8.5 m at n = 20), while the default target moves with it and charges nothing extra.
    The anchor is what the drones' negotiated centre p̂ (observation [4:6]) holds without a reference."""
    from herdsim.envs import HerdParallelEnv
    from herdsim.envs.benchmark.tasks import AggregateTask

    def cohesion_while_pushed(task_params, push_steps):
        env = HerdParallelEnv(n_drones=20, task_params=task_params)
        env.reset(seed=5)
        start = env.unwrapped.core.batch.positions[0, :, :2].mean(axis=0).copy()
        cohesion = []
        for step in range(push_steps + 700):  # accelerate together to 3 m/s, then coast 14 s (steps of 0.02 s)
            push = np.array([1.5, 0.0], np.float32) if step < push_steps else np.zeros(2, np.float32)
            _, _, _, _, infos = env.step({a: push for a in env.agents})
            cohesion.append(np.mean([info["reward_terms"]["cohesion"] for info in infos.values()]))
        moved = np.linalg.norm(env.unwrapped.core.batch.positions[0, :, :2].mean(axis=0) - start)
        centre = env.unwrapped.core.batch.negotiator.centre.p_hat.reshape(20, 2)
        return np.array(cohesion), moved, np.linalg.norm(centre.mean(axis=0) - start)

    anchored, moved, centre_offset = cohesion_while_pushed(AggregateTask(anchored=True), 100)
    free, moved_free, _ = cohesion_while_pushed(None, 100)
    assert moved == pytest.approx(moved_free) and moved > 2 * 2 * 8.5  # the same flight, beyond 2R
    assert centre_offset < 0.5  # p̂ stayed at the start centroid: the drones observe the anchor
    assert anchored[-1] == pytest.approx(-RewardParams().cohesion)  # the full weight, every drone
    assert free[-1] > -0.5 * RewardParams().cohesion  # the group's own centroid moved with it
    assert np.all(np.diff(anchored[100:]) <= 1e-12)  # it grows while the swarm coasts away
    idle_anchored, _, _ = cohesion_while_pushed(AggregateTask(anchored=True), 0)
    idle_free, _, _ = cohesion_while_pushed(None, 0)
    np.testing.assert_allclose(idle_anchored, idle_free, atol=0.02)  # a swarm that stays pays the same
