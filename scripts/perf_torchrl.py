"""``herdsim perf torchrl``: collection speed of the native TorchRL env against TorchRL's PettingZooWrapper.

Both collect random actions (TorchRL's ``RandomPolicy`` over the action spec) with a TorchRL ``Collector``
on the same configuration: point masses, task aggregate, ``--worlds`` × ``--drones``, episodes going on
across batches, a world reset where its episode ends. The native env
(:func:`herdsim.envs.torchrl_env`) steps every world in one batched core; the baseline is
``PettingZooWrapper`` over :func:`herdsim.envs.parallel_env` (``use_mask=True``, ``done_on_any=False`` so
that a lost drone does not reset the swarm, ``return_state=True`` since the native env gives the state
too), one world per wrapper, so its rate per agent-step is that of ``--worlds`` such wrappers stepped one
after another (``--serial`` also times them as one ``SerialEnv``). The first row of each round is the
floor: the batched core alone (numpy random actions, ``state()``, resets), no TorchRL around it.

An agent-step is one drone slot of one world-step (what a multi-agent learner receives: frames × N); the
live column counts only drones still in their episode at the step (random drones collide and leave). Each
round times the native env and the wrapper back to back, for about ``--seconds`` each; the ratio is taken
per round (on live agent-steps) and its median reported, since the machine may be shared.
``--json PATH`` writes every row.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

ROUND_KEYS = ("core", "native", "pettingzoo", "serial")


def core_floor(worlds: int, n: int, seconds: float, seed: int, control_rate: float) -> dict[str, float]:
    """The batched core alone with the same random actions, state and resets: the floor under the native env."""
    import numpy as np

    from herdsim.envs.core import SwarmCore
    from herdsim.envs.swarm_env import SwarmEnvConfig

    core = SwarmCore(SwarmEnvConfig(n_drones=n, task="aggregate", control_rate_hz=control_rate), n_worlds=worlds)
    rngs = [np.random.default_rng(seed + i) for i in range(worlds)]
    actor = np.random.default_rng(seed)
    core.reset(rngs)
    steps = live = 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        result = core.step(actor.uniform(core.action_low, core.action_high, (worlds, n, core.act_dim)))
        core.state()
        steps += 1
        live += int(result.acted.sum())
        if result.ended.any():
            ended = np.flatnonzero(result.ended)
            core.reset_worlds(ended, [rngs[w] for w in ended])
    core.close()
    return {"agent_steps_per_s": steps * worlds * n / elapsed, "live_agent_steps_per_s": live / elapsed,
            "mean_live": live / (steps * worlds), "ms_per_world_step": 1e3 * elapsed / (steps * worlds)}


def collect(env: Any, frames_per_batch: int, seconds: float, n: int) -> dict[str, float]:
    """Agent-steps per second of a ``Collector`` with random actions on ``env`` for about ``seconds``."""
    from torchrl.collectors import Collector

    collector = Collector(env, policy=None, frames_per_batch=frames_per_batch, total_frames=-1)
    it = iter(collector)
    next(it)  # warm-up batch: first resets, lazy initialisation
    frames = live = 0
    start = time.perf_counter()
    while True:
        batch = next(it)
        frames += batch.numel()
        live += int(batch.get(("drones", "mask")).sum())
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    collector.shutdown()
    world_steps = frames
    return {"agent_steps_per_s": world_steps * n / elapsed, "live_agent_steps_per_s": live / elapsed,
            "mean_live": live / world_steps, "ms_per_world_step": 1e3 * elapsed / world_steps}


def pettingzoo_env(n: int, seed: int, control_rate: float) -> Any:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from herdsim.envs import parallel_env

    agents = [f"drone_{i}" for i in range(n)]
    env = PettingZooWrapper(env=parallel_env(backend="pointmass", n_drones=n, task="aggregate", seed=seed,
                                             control_rate_hz=control_rate),
                            use_mask=True, group_map={"drones": agents}, categorical_actions=False,
                            done_on_any=False, return_state=True)
    env.set_seed(seed)
    return env


def measure_round(worlds: int, n: int, seconds: float, seed: int, control_rate: float, serial: bool
                  ) -> dict[str, dict[str, float]]:
    """One round: the native env, one PettingZooWrapper (and optionally a SerialEnv of ``worlds`` of them)."""
    from herdsim.envs import torchrl_env

    out = {"core": core_floor(worlds, n, seconds, seed, control_rate)}
    native = torchrl_env(n_worlds=worlds, n_drones=n, task="aggregate", control_rate_hz=control_rate)
    native.set_seed(seed)
    out["native"] = collect(native, worlds * 50, seconds, n)
    native.close(raise_if_closed=False)
    wrapper = pettingzoo_env(n, seed, control_rate)
    out["pettingzoo"] = collect(wrapper, 50, seconds, n)
    wrapper.close(raise_if_closed=False)
    if serial:
        from torchrl.envs import SerialEnv

        batched = SerialEnv(worlds, [lambda w=w: pettingzoo_env(n, seed + w, control_rate) for w in range(worlds)])
        out["serial"] = collect(batched, worlds * 5, seconds, n)
        batched.close(raise_if_closed=False)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="herdsim perf torchrl", description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", type=int, default=32, help="worlds of the native env (default 32)")
    parser.add_argument("--drones", type=int, default=20, help="drones per world (default 20)")
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (native and wrapper back to back)")
    parser.add_argument("--control-rate", type=float, default=50.0, help="control steps per second (Hz)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--serial", action="store_true", help="also time a SerialEnv of --worlds wrappers")
    parser.add_argument("--json", metavar="PATH", help="also write every row, with named fields, to this file")
    args = parser.parse_args(argv)
    from herdsim.envs.io import user_input
    from herdsim.envs.swarm_env import SwarmEnvConfig

    with user_input():  # the env's own bounds, in one line before anything is measured
        SwarmEnvConfig(n_drones=args.drones, control_rate_hz=args.control_rate)
        if not 1 <= args.worlds <= 4096 or args.repeats < 1 or args.seconds <= 0:
            raise ValueError(f"--worlds must be in [1, 4096] (got {args.worlds}), --repeats >= 1 (got "
                             f"{args.repeats}), --seconds > 0 (got {args.seconds})")
    import torch

    print(f"point masses, task aggregate, {args.worlds} worlds × {args.drones} drones, random actions, "
          f"Collector; torch threads {torch.get_num_threads()}; {args.repeats} rounds of ~{args.seconds:g} s each\n")
    print("| round | env | agent-steps/s | live agent-steps/s | mean live drones | ms per world-step | "
          "native ÷ this (live) |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    rows, ratios = [], []
    for k in range(args.repeats):
        r = measure_round(args.worlds, args.drones, args.seconds, args.seed, args.control_rate, args.serial)
        for name in ROUND_KEYS:
            if name not in r:
                continue
            row = r[name]
            ratio = r["native"]["live_agent_steps_per_s"] / row["live_agent_steps_per_s"]
            label = {"core": f"(floor) SwarmCore alone (B = {args.worlds})",
                     "native": f"native torchrl_env (B = {args.worlds})", "pettingzoo": "PettingZooWrapper (1 world)",
                     "serial": f"SerialEnv of {args.worlds} PettingZooWrappers"}[name]
            print(f"| {k + 1} | {label} | {row['agent_steps_per_s']:,.0f} | {row['live_agent_steps_per_s']:,.0f} "
                  f"| {row['mean_live']:.1f} | {row['ms_per_world_step']:.3f} | {ratio:.1f} |", flush=True)
            rows.append({"round": k + 1, "env": name, "worlds": args.worlds if name != "pettingzoo" else 1,
                         "drones": args.drones, **row, "ratio_native_over_this": ratio})
        ratios.append(r["native"]["live_agent_steps_per_s"] / r["pettingzoo"]["live_agent_steps_per_s"])
    natives = [row["live_agent_steps_per_s"] for row in rows if row["env"] == "native"]
    print(f"\nmedian native: {statistics.median(natives):,.0f} live agent-steps/s; median ratio native ÷ "
          f"PettingZooWrapper: {statistics.median(ratios):.1f}× (rounds: {', '.join(f'{x:.1f}' for x in ratios)})")
    serial = [row["ratio_native_over_this"] for row in rows if row["env"] == "serial"]
    if serial:
        print(f"median ratio native ÷ SerialEnv of PettingZooWrappers: {statistics.median(serial):.1f}×")
    if args.json:
        from herdsim.envs.io import write_json

        write_json(args.json, {"benchmark": "torchrl", "control_rate_hz": args.control_rate, "rows": rows,
                               "median_ratio": statistics.median(ratios)})
        print(f"\nwrote {args.json}")
