"""``herdsim perf env``: agent-steps per second of the PettingZoo env, random and scripted, both backends.

An agent-step is one drone's share of one ``ParallelEnv.step`` (n agent-steps per env step). Each row
runs the aggregate task's 30 s episodes for about ``--seconds`` of wall time from a seeded reset: once
with uniform random actions in the action box, once with the scripted shepherding policy (observations
stacked, the batched policy, actions unstacked). Random drones disperse and some collide, so the mean
number of live drones is shown. "env overhead" is the share of a step spent on what the API adds around
the physics and the swarm's communication layer (metric graph, negotiation, line-of-sight roles):
building observations, computing rewards and packing dicts.
"""

from __future__ import annotations

import argparse
import importlib.util
import time

import numpy as np

from herdsim.controllers.observation_layout import build_observations
from herdsim.controllers.policies import ShepherdingPolicy
from herdsim.envs.pettingzoo_env import HerdParallelEnv
from herdsim.envs.tasks import reward_terms


def _run(penv: HerdParallelEnv, seconds: float, act) -> tuple[float, float, float]:
    """Agent-steps/s, mean seconds per env step and mean live drones of ``act(obs) -> actions``."""
    obs, _ = penv.reset(seed=0)
    agent_steps, steps, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds or steps < 5:
        agent_steps += len(penv.agents)
        obs, *_ = penv.step(act(obs))
        steps += 1
        if not penv.agents:
            obs, _ = penv.reset()
    elapsed = time.perf_counter() - start
    return agent_steps / elapsed, elapsed / steps, agent_steps / steps


def _random_actions(penv: HerdParallelEnv, seed: int = 0):
    """Uniform actions in the box, drawn in one batch per step (the sampling is not the env's cost)."""
    rng = np.random.default_rng(seed)
    low, high = penv.core.action_low, penv.core.action_high

    def act(obs: dict) -> dict:
        actions = rng.uniform(low, high, (len(obs), low.shape[0])).astype(np.float32)
        return dict(zip(obs, actions, strict=True))

    return act


def _scripted_actions(penv: HerdParallelEnv):
    """The shepherding policy on the stacked observations."""
    policy = ShepherdingPolicy()

    def act(obs: dict) -> dict:
        agents = list(obs)
        return dict(zip(agents, policy(np.stack([obs[a] for a in agents])), strict=True))

    return act


def overhead(penv: HerdParallelEnv, steps: int, act) -> float:
    """Share of ``ParallelEnv.step`` time under ``act`` spent on observations, rewards and dict packing.

    One rollout: each step times the whole ``ParallelEnv.step`` and the core step inside it (the rest is
    dict packing), then times building the observations and the rewards again on that step's inputs.
    """
    core = penv.core
    core_step = core.step
    spent = {"core": 0.0}

    def timed_step(actions: np.ndarray):
        start = time.perf_counter()
        out = core_step(actions)
        spent["core"] += time.perf_counter() - start
        return out

    core.step = timed_step
    obs, _ = penv.reset(seed=1)
    par = extra = 0.0
    for _ in range(steps):
        actions = act(obs)  # the policy is not the env's cost
        start = time.perf_counter()
        obs, *_ = penv.step(actions)
        par += time.perf_counter() - start
        ctx = core.context
        start = time.perf_counter()
        build_observations(core.layout, core.backend.velocities() / core.config.scale, ctx.altitude_error,
                           core.negotiator.centre, ctx.positions, core.los, core.herding, core.alive)
        reward_terms(ctx, core.config.rewards, core.config.sensing_range)
        extra += time.perf_counter() - start
        if not penv.agents:
            obs, _ = penv.reset()
    core.step = core_step
    return (extra + par - spent["core"]) / par


def measure(backend: str, n: int, seconds: float, control_rate: float) -> dict:
    """One table row: agent-steps/s with random and scripted actions, and the env overhead."""
    def make() -> HerdParallelEnv:
        return HerdParallelEnv(backend=backend, n_drones=n, task="aggregate", control_rate_hz=control_rate)

    penv = make()
    random_rate, random_step, live = _run(penv, seconds, _random_actions(penv))
    penv = make()
    scripted_rate, scripted_step, _ = _run(penv, seconds, _scripted_actions(penv))
    random_env, scripted_env = make(), make()
    return {"backend": backend, "n": n, "random": random_rate, "scripted": scripted_rate, "live": live,
            "random_ms": random_step * 1e3, "scripted_ms": scripted_step * 1e3,
            "overhead_random": overhead(random_env, max(20, int(0.5 * seconds / random_step)),
                                        _random_actions(random_env, 1)),
            "overhead_scripted": overhead(scripted_env, max(20, int(0.5 * seconds / scripted_step)),
                                          _scripted_actions(scripted_env))}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="herdsim perf env", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 200])
    parser.add_argument("--backends", nargs="+", default=["pointmass", "mujoco"],
                        choices=["pointmass", "mujoco"])
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per measurement")
    parser.add_argument("--control-rate", type=float, default=50.0, help="control steps per second (Hz)")
    args = parser.parse_args(argv)
    backends = [b for b in args.backends
                if b == "pointmass" or importlib.util.find_spec("herdsim.envs.quadrotor") is not None]
    print(f"control rate {args.control_rate:g} Hz, task aggregate, one process "
          "(numpy threads as configured; set OMP_NUM_THREADS=1 for one core)\n")
    print("| backend | n | agent-steps/s, random | (mean live drones) | agent-steps/s, scripted "
          "| ms/step random | ms/step scripted | env overhead, random | env overhead, scripted |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for backend in backends:
        for n in args.sizes:
            r = measure(backend, n, args.seconds, args.control_rate)
            print(f"| {r['backend']} | {r['n']} | {r['random']:,.0f} | {r['live']:.1f} "
                  f"| {r['scripted']:,.0f} | {r['random_ms']:.2f} | {r['scripted_ms']:.2f} "
                  f"| {100 * r['overhead_random']:.0f} % | {100 * r['overhead_scripted']:.0f} % |",
                  flush=True)
