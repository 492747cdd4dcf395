"""``herdsim perf pointmass``: control steps per second of the full shepherding scheme on point masses.

Each control step is the whole scheme: metric graph (compiled: dense table or cells), 10 negotiation sub-steps,
line-of-sight roles and the law, plus the double-integrator update (positions are put back after each
step, so the timed layout is the one named). Two layouts per size, since the cost
follows the number of metric neighbours: ``start`` is a scenario-like attachment cloud (spacing 6 m, as
cases 1 and 3 start) and ``settled`` a jittered hexagonal lattice at 1.8 m, the compact state the scheme
converges to (SPEC §2.3: tens of neighbours within r_s).

This times the scheme's own arithmetic on a held layout, not an episode runner: episodes, the env and the
study (``herdsim repro``) run through the one swarm core, timed by ``herdsim perf env``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from herdsim.controllers import graph_kernels
from herdsim.controllers.negotiation import NegotiationParams
from herdsim.controllers.shepherding import ShepherdingController
from herdsim.envs.benchmark.scenarios import attachment_cloud
from herdsim.envs.physics.pointmass import PointMassSwarm


def settled_lattice(n: int, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """``(n, 2)``: the n lattice points nearest the origin of a hexagonal lattice, jittered by 5 %."""
    side = int(np.ceil(np.sqrt(n))) + 4
    q, r = np.meshgrid(np.arange(-side, side + 1), np.arange(-side, side + 1))
    points = spacing * np.column_stack([(q + r / 2.0).ravel(), (r * np.sqrt(3) / 2.0).ravel()])
    points = points[np.argsort(np.linalg.norm(points, axis=1), kind="stable")[:n]]
    return points + rng.normal(0.0, 0.05 * spacing, points.shape)


LAYOUTS = {
    "start": lambda n, rng: attachment_cloud(n, 6.0, rng),
    "settled": lambda n, rng: settled_lattice(n, 1.8, rng),
}


def measure(n: int, seconds: float, layout: str = "settled", substeps: int = 10, seed: int = 0) -> dict:
    """Steps/s of the shepherding scheme at ``n`` robots, timed over about ``seconds`` of wall time."""
    rng = np.random.default_rng(seed)
    positions = LAYOUTS[layout](n, rng)
    controller = ShepherdingController(negotiation=NegotiationParams(substeps=substeps))
    swarm = PointMassSwarm(positions, dt=0.01)
    controller.reset(swarm.state())
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        swarm.step(controller(swarm.state(), swarm.dt))
        swarm.positions[:] = positions  # hold the layout: the cost depends on it, not on the motion
        steps += 1
    elapsed = time.perf_counter() - start
    degree = controller.graph.degree.mean()
    return {"n": n, "layout": layout, "steps_per_s": steps / elapsed,
            "us_per_robot_step": elapsed / steps / n * 1e6, "mean_degree": degree}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="herdsim perf pointmass", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000, 5000])
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per size")
    parser.add_argument("--substeps", type=int, default=10)
    parser.add_argument("--json", metavar="PATH", help="also write every row, with named fields, to this file")
    args = parser.parse_args(argv)
    graph_kernels.warm_up(lambda line: print(line, flush=True))  # a cold cache compiles here, not in a timed step
    print("| layout | n | control steps/s | µs per robot-step | vs n=200 per robot | mean metric degree |")
    print("|---|---:|---:|---:|---:|---:|")
    written = []
    for layout in LAYOUTS:
        rows = [measure(n, args.seconds, layout, args.substeps) for n in args.sizes]
        base = next((r for r in rows if r["n"] == 200), rows[0])
        for r in rows:
            ratio = r["us_per_robot_step"] / base["us_per_robot_step"]
            print(f"| {layout} | {r['n']} | {r['steps_per_s']:.0f} | {r['us_per_robot_step']:.2f} | {ratio:.2f}x "
                  f"| {r['mean_degree']:.1f} |", flush=True)
            written.append({**r, "per_robot_vs_200": ratio})
    if args.json:
        from herdsim.envs.io import write_json

        write_json(args.json, {"benchmark": "pointmass", "substeps": args.substeps, "rows": written})
        print(f"\nwrote {args.json}")
