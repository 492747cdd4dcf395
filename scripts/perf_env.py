"""``herdsim perf env``: agent-steps per second of the environments, random and scripted, both backends.

Two interfaces over the same core: the PettingZoo ``ParallelEnv`` (per-agent dicts in and out) and the
Gymnasium env (the whole swarm as one ``(n, act_dim)`` action and one ``(n, obs_dim)`` observation, for
centralised or vectorised learners). An agent-step is one live drone's share of one ``step`` call. Each row
runs the aggregate task's 30 s episodes for about ``--seconds`` of wall time from a seeded reset: once with
uniform random actions in the action box, once with the scripted shepherding policy (the batched policy on
the stacked observations). Random drones collide and leave (PettingZoo) or end the episode (Gymnasium: any
termination ends it), so the mean number of live drones is shown. "env overhead" is the share of a step
spent outside the core's step: computing the rewards and what the interface adds (dicts, stacking, checks).
The observations are built inside the core's one compiled call with the metric graph, the negotiation and the
line-of-sight roles, so they count as the core's.

A third table measures the native vector env (``--vector 1x20 16x20 64x20 16x50``): B worlds of N drones
in one batched core, and the cost per agent-step relative to one world of the same N. ``--json PATH``
writes every row with named fields.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from herdsim.controllers.policies import ShepherdingPolicy
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.gym_env import HerdGymEnv
from herdsim.envs.pettingzoo_env import HerdParallelEnv
from herdsim.envs.swarm_env import SwarmEnvConfig
from herdsim.envs.vector_env import HerdVectorEnv

APIS = ("parallel", "gym")
"""The interfaces measured: PettingZoo's ``ParallelEnv`` and the stacked Gymnasium env."""


@dataclass
class Interface:
    """One environment behind a uniform timing loop.

    Attributes:
        env: the environment.
        core: its :class:`SingleWorldCore`.
        stack: observations as returned by the env → ``(n_live, obs_dim)`` array of the live drones.
        unstack: ``(n_live, act_dim)`` actions → what the env's ``step`` takes.
        ended: the step's return value → True when the episode is over.
    """

    env: Any
    core: SingleWorldCore
    stack: Callable[[Any], np.ndarray]
    unstack: Callable[[np.ndarray], Any]
    ended: Callable[[tuple], bool]

    def live(self) -> int:
        return int(self.core.alive.sum())


def make_interface(api: str, **config: Any) -> Interface:
    """The ``api`` ('parallel' or 'gym') env over ``config``, wrapped for :func:`rollout`."""
    if api == "parallel":
        env = HerdParallelEnv(**config)

        def unstack(actions: np.ndarray) -> dict:
            return dict(zip(env.agents, actions, strict=True))

        return Interface(env, env.core, lambda obs: np.stack([obs[a] for a in env.agents]), unstack,
                         lambda out: not env.agents)
    env = HerdGymEnv(**config)
    return Interface(env, env.core, lambda obs: obs, lambda actions: actions, lambda out: out[2] or out[3])


def random_policy(core: SingleWorldCore, seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """Uniform actions in the box, one batch per step (the sampling is not the env's cost)."""
    rng = np.random.default_rng(seed)
    low, high = core.action_low, core.action_high
    return lambda obs: rng.uniform(low, high, (len(obs), low.shape[0])).astype(np.float32)


def scripted_policy(core: SingleWorldCore) -> Callable[[np.ndarray], np.ndarray]:
    """The shepherding policy on the stacked observations (zero rows of lost drones give zero actions)."""
    return ShepherdingPolicy()


def rollout(face: Interface, seconds: float, policy: Callable[[np.ndarray], np.ndarray]) -> dict[str, float]:
    """Agent-steps/s, seconds per step and mean live drones over about ``seconds`` of wall time."""
    obs = face.env.reset(seed=0)[0]
    agent_steps, steps, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds or steps < 5:
        agent_steps += face.live()
        out = face.env.step(face.unstack(policy(face.stack(obs))))
        obs, steps = out[0], steps + 1
        if face.ended(out):
            obs = face.env.reset()[0]
    elapsed = time.perf_counter() - start
    return {"rate": agent_steps / elapsed, "step_s": elapsed / steps, "live": agent_steps / steps}


def overhead(face: Interface, steps: int, policy: Callable[[np.ndarray], np.ndarray]) -> float:
    """Share of the env's ``step`` time under ``policy`` spent outside the core's step: the reward terms
    (scored when the env reads them) and the interface's packing (dicts, stacking, checks).

    The observations are built inside the core's compiled control step (``graph_kernels.swarm_control_step``),
    a few microseconds that cannot be timed apart, so they count as the core's. (Before the step was fused,
    this re-timed the numpy observation builder and the rewards on each step's inputs and added them, which
    counted the rewards twice.)
    """
    core = face.core
    core_step = core.step
    spent = {"core": 0.0}

    def timed_step(actions: np.ndarray):
        start = time.perf_counter()
        out = core_step(actions)
        spent["core"] += time.perf_counter() - start
        return out

    core.step = timed_step
    obs = face.env.reset(seed=1)[0]
    total = 0.0
    for _ in range(steps):
        actions = face.unstack(policy(face.stack(obs)))  # the policy is not the env's cost
        start = time.perf_counter()
        out = face.env.step(actions)
        total += time.perf_counter() - start
        obs = face.env.reset()[0] if face.ended(out) else out[0]
    core.step = core_step
    return (total - spent["core"]) / total


def measure(api: str, backend: str, n: int, seconds: float, control_rate: float) -> dict:
    """One table row: agent-steps/s with random and scripted actions, and the env overhead."""
    def make() -> Interface:
        return make_interface(api, backend=backend, n_drones=n, task="aggregate", control_rate_hz=control_rate)

    row: dict[str, Any] = {"api": api, "backend": backend, "n": n}
    for name, policy_of in (("random", random_policy), ("scripted", scripted_policy)):
        face = make()
        result = rollout(face, seconds, policy_of(face.core))
        row[name], row[f"{name}_ms"], row[f"{name}_live"] = result["rate"], result["step_s"] * 1e3, result["live"]
        face = make()
        policy = random_policy(face.core, 1) if name == "random" else policy_of(face.core)
        row[f"overhead_{name}"] = overhead(face, max(20, int(0.5 * seconds / result["step_s"])), policy)
    return row


def measure_vector(backend: str, worlds: int, n: int, seconds: float, control_rate: float) -> dict:
    """One vector-env row: agent-steps/s of ``worlds × n`` drones under random and scripted actions.

    The native vector env (:class:`~herdsim.envs.vector_env.HerdVectorEnv`) steps every world in one call
    and resets finished worlds in the same step; an agent-step is one drone that acted in one world-step.
    """
    row: dict[str, Any] = {"api": "vector", "backend": backend, "worlds": worlds, "n": n}
    for name in ("random", "scripted"):
        envs = HerdVectorEnv(num_envs=worlds, backend=backend, n_drones=n, task="aggregate",
                             control_rate_hz=control_rate)
        rng = np.random.default_rng(0)
        low, high = envs.core.action_low, envs.core.action_high
        shepherd = ShepherdingPolicy()
        obs, _ = envs.reset(seed=0)
        agent_steps, steps, start = 0, 0, time.perf_counter()
        while time.perf_counter() - start < seconds or steps < 5:
            if name == "random":
                actions = rng.uniform(low, high, (worlds, n, low.shape[0])).astype(np.float32)
            else:
                actions = shepherd(obs.reshape(worlds * n, -1)).reshape(worlds, n, -1)
            obs, _, _, _, infos = envs.step(actions)
            agent_steps += int(infos["acted"].sum())
            steps += 1
        elapsed = time.perf_counter() - start
        row[name], row[f"{name}_ms"] = agent_steps / elapsed, 1e3 * elapsed / steps
        envs.close()
    return row


def parse_batch(text: str) -> tuple[int, int]:
    """``"16x20"`` → ``(16, 20)`` (worlds × drones)."""
    try:
        worlds, n = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WORLDSxDRONES, e.g. 16x20") from None
    if worlds < 1 or n < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: need at least 1 world of at least 2 drones")
    return worlds, n


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="herdsim perf env", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 200])
    parser.add_argument("--backends", nargs="+", default=["pointmass", "mujoco"],
                        choices=["pointmass", "mujoco"])
    parser.add_argument("--apis", nargs="+", default=list(APIS), choices=APIS)
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per measurement")
    parser.add_argument("--control-rate", type=float, default=50.0, help="control steps per second (Hz)")
    parser.add_argument("--vector", type=parse_batch, nargs="*", default=[(1, 20), (16, 20), (64, 20), (16, 50)],
                        metavar="BxN", help="vector-env rows, worlds x drones (none: skip them)")
    parser.add_argument("--json", metavar="PATH", help="also write every row, with named fields, to this file")
    args = parser.parse_args(argv)
    from herdsim.envs.io import user_input

    with user_input():  # the env's own bounds (rate, sizes), in one line before anything is measured
        for backend, n in itertools.product(args.backends, {*args.sizes, *(n for _, n in args.vector)}):
            SwarmEnvConfig(backend=backend, n_drones=n, task="aggregate", control_rate_hz=args.control_rate)
    rows: list[dict] = []
    backends = [b for b in args.backends
                if b == "pointmass" or importlib.util.find_spec("herdsim.envs.physics.quadrotor") is not None]
    print(f"control rate {args.control_rate:g} Hz, task aggregate, one process "
          "(numpy threads as configured; set OMP_NUM_THREADS=1 for one core)\n")
    print("| interface | backend | n | agent-steps/s, random | (mean live drones) | agent-steps/s, scripted "
          "| ms/step random | ms/step scripted | env overhead, random | env overhead, scripted |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for backend in backends:
        for n in args.sizes:
            for api in args.apis:
                r = measure(api, backend, n, args.seconds, args.control_rate)
                rows.append(r)
                print(f"| {r['api']} | {r['backend']} | {r['n']} | {r['random']:,.0f} | {r['random_live']:.1f} "
                      f"| {r['scripted']:,.0f} | {r['random_ms']:.2f} | {r['scripted_ms']:.2f} "
                      f"| {100 * r['overhead_random']:.0f} % | {100 * r['overhead_scripted']:.0f} % |",
                      flush=True)
    vector = [(b, w, n) for b in backends for w, n in args.vector]
    if vector:
        print("\nNative vector env (`gymnasium.make_vec(..., vectorization_mode=\"vector_entry_point\")`), "
              "every world stepped in one call; per agent-step relative to 1 world of the same size:\n")
        print("| backend | worlds × drones | agent-steps/s, random | agent-steps/s, scripted | ms/step random "
              "| ms/step scripted | cost per agent-step vs 1 world (scripted) |")
        print("|---|---|---:|---:|---:|---:|---:|")
        one_world: dict[tuple[str, int], float] = {}  # scripted agent-steps/s of 1 world of n drones
        for backend, worlds, n in vector:
            r = measure_vector(backend, worlds, n, args.seconds, args.control_rate)
            if worlds == 1:
                one_world[(backend, n)] = r["scripted"]
            elif (backend, n) not in one_world:
                one_world[(backend, n)] = measure_vector(backend, 1, n, args.seconds, args.control_rate)["scripted"]
            r["cost_vs_one_world"] = one_world[(backend, n)] / r["scripted"]
            rows.append(r)
            print(f"| {backend} | {worlds} × {n} | {r['random']:,.0f} | {r['scripted']:,.0f} | {r['random_ms']:.2f} "
                  f"| {r['scripted_ms']:.2f} | {r['cost_vs_one_world']:.2f} |", flush=True)
    if args.json:
        from herdsim.envs.io import write_json

        write_json(args.json, {"benchmark": "env", "control_rate_hz": args.control_rate, "rows": rows})
        print(f"\nwrote {args.json}")
