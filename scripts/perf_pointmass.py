"""``herdsim perf pointmass``: control steps per second of the full shepherding scheme on point masses.

Each control step is the whole scheme: metric graph (cKDTree), negotiation with 10 sub-steps,
line-of-sight roles and the law, plus the double-integrator update. Swarms are compact attachment
clouds (spacing 3 m, so robots have tens of metric neighbours, as in a settled swarm).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from herdsim.controllers.negotiation import NegotiationParams
from herdsim.controllers.shepherding import ShepherdingController
from herdsim.envs.pointmass import PointMassSwarm
from herdsim.envs.scenarios import attachment_cloud


def measure(n: int, seconds: float, substeps: int = 10, seed: int = 0) -> dict:
    """Steps/s of the shepherding scheme at ``n`` robots, timed over about ``seconds`` of wall time."""
    rng = np.random.default_rng(seed)
    swarm = PointMassSwarm(attachment_cloud(n, 3.0, rng), dt=0.01)
    controller = ShepherdingController(negotiation=NegotiationParams(substeps=substeps))
    controller.reset(swarm.state())
    for _ in range(3):  # warm-up
        swarm.step(controller(swarm.state(), swarm.dt))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        swarm.step(controller(swarm.state(), swarm.dt))
        steps += 1
    elapsed = time.perf_counter() - start
    degree = controller.graph.degree.mean()
    return {"n": n, "steps_per_s": steps / elapsed, "us_per_robot_step": elapsed / steps / n * 1e6,
            "mean_degree": degree}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="herdsim perf pointmass", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000, 5000])
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per size")
    parser.add_argument("--substeps", type=int, default=10)
    args = parser.parse_args(argv)
    rows = [measure(n, args.seconds, args.substeps) for n in args.sizes]
    base = next((r for r in rows if r["n"] == 200), rows[0])
    print("| n | control steps/s | µs per robot-step | vs n=200 per robot | mean metric degree |")
    print("|---:|---:|---:|---:|---:|")
    for r in rows:
        ratio = r["us_per_robot_step"] / base["us_per_robot_step"]
        print(f"| {r['n']} | {r['steps_per_s']:.0f} | {r['us_per_robot_step']:.2f} | {ratio:.2f}x | "
              f"{r['mean_degree']:.1f} |")
