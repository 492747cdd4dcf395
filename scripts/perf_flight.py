"""``herdsim perf flight``: speed of the MuJoCo quadrotor flight stack against raw ``mj_step``.

    herdsim perf flight                     # N = 1, 10, 50, 200, 1000
    python -m herdsim.scripts.perf_flight --drones 50 200 --seconds 1

For each swarm size it prints one Markdown row: the model build time (compose + compile, first build in
this process), raw ``mj_step`` physics steps per second (the same model from the same hovering state with
the same applied wrench held constant, no control; best round), the full stack hovering (altitude hold,
converter, attitude loop, motor lag, wrench) in physics steps per second, its real-time factor, the ratio
full / raw (median over rounds), the flight stack's own cost per physics step (full minus raw) and the cost
per drone-step. One core, wall-clock timings; raw and full are timed in alternating rounds of one run, so
their ratios hold on a shared machine.

The flight stack is compiled (:mod:`herdsim.controllers.flight_kernels`); the first swarm of the run loads or
compiles the kernels, and ``--json PATH`` writes the rows, the mission and the issue-11 ratios (hover at
N = 50 over raw ``mj_step``, per drone-step at N = 1000 over N = 50, mission over raw) with named fields.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import replace

import mujoco
import numpy as np

from herdsim.controllers import flight_kernels
from herdsim.envs.physics.quadrotor import FlightConfig, QuadrotorSwarm, build_model

DEFAULT_SIZES = (1, 10, 50, 200, 1000)


def _round_rates(steps: dict, budget_s: float, rounds: int = 40) -> dict[str, list[float]]:
    """Calls-per-second of each callable in ``steps`` in each of ``rounds`` alternating rounds.

    Each round gives every callable ``budget_s / rounds`` seconds, one after the other, so the callables of
    one round ran under the same load of a shared machine: their ratio in that round is fair, and the median
    over rounds discards the disturbed ones.
    """
    rates: dict[str, list[float]] = {name: [] for name in steps}
    for step in steps.values():
        step()  # warm-up
    for _ in range(rounds):
        for name, step in steps.items():
            calls, start = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - start) < budget_s / rounds:
                step()
                calls += 1
            rates[name].append(calls / elapsed)
    return rates


def _hovering(n: int, config: FlightConfig) -> tuple[Callable[[], None], Callable[[], None]]:
    """A hovering swarm of ``n``: (one control step of the full stack, the same number of raw ``mj_step``).

    The raw steps run on their own MjData copied from the swarm's hovering state and wrench (held constant).
    """
    cfg = replace(config, n_drones=n)
    swarm = QuadrotorSwarm(cfg)
    z_ref = swarm.positions()[:, 2]
    acc = np.zeros((n, 2))
    for _ in range(5):
        swarm.step_acceleration(acc, z_ref)  # sets the contact flag as in flight; a hovering state
    model, data = swarm.model, mujoco.MjData(swarm.model)
    data.qpos[:], data.qvel[:] = swarm.data.qpos, swarm.data.qvel  # the same flight state, not exact rest: at
    data.xfrc_applied[:] = swarm.data.xfrc_applied  # zero velocity mj_step is ~7 % cheaper (measured, N = 50)

    def raw_control_step() -> None:
        for _ in range(cfg.n_substeps):
            mujoco.mj_step(model, data)

    return (lambda: swarm.step_acceleration(acc, z_ref)), raw_control_step


def measure(n: int, config: FlightConfig, budget_s: float = 1.0) -> dict[str, float]:
    """One row of the table for ``n`` drones (see the module docstring for the columns)."""
    cfg = replace(config, n_drones=n)
    start = time.perf_counter()
    build_model(n, cfg)
    build_s = time.perf_counter() - start
    full_step, raw_step = _hovering(n, cfg)
    rates = _round_rates({"raw": raw_step, "full": full_step}, budget_s)
    raw, full = max(rates["raw"]) * cfg.n_substeps, max(rates["full"]) * cfg.n_substeps  # the least disturbed
    ratio = float(np.median(np.divide(rates["raw"], rates["full"])))  # time full / raw, round by round
    return {
        "n": n, "build_s": build_s, "raw": raw, "full": full, "rtf": full * cfg.physics_dt, "ratio": ratio,
        "raw_us": 1e6 / raw, "full_us": 1e6 / full, "stack_us": 1e6 * (1.0 / full - 1.0 / raw),
        "us_per_drone": 1e6 / (full * n), "stack_us_per_drone": 1e6 * (1.0 / full - 1.0 / raw) / n,
    }


def run(sizes: tuple[int, ...] = DEFAULT_SIZES, config: FlightConfig | None = None,
        budget_s: float = 1.0) -> list[dict[str, float]]:
    """Measure every swarm size, print the Markdown table and return its rows."""
    cfg = config or FlightConfig()
    print(f"physics_dt = {cfg.physics_dt * 1e3:g} ms, integrator = {cfg.integrator}, control_dt = "
          f"{cfg.control_dt * 1e3:g} ms, floor_contact = {cfg.floor_contact} (airborne: contacts skipped)\n")
    print("| N | build (s) | raw mj_step (steps/s) | full stack (steps/s) | real-time factor | full / raw "
          "| stack cost (µs/step) | µs per drone-step |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    for n in sizes:
        r = measure(n, cfg, budget_s)
        rows.append(r)
        print(f"| {n} | {r['build_s']:.2f} | {r['raw']:,.0f} | {r['full']:,.0f} | {r['rtf']:,.1f} "
              f"| {r['ratio']:.2f} | {r['stack_us']:.1f} | {r['us_per_drone']:.2f} |", flush=True)
    return rows


def measure_scaling(small: int, large: int, config: FlightConfig, budget_s: float = 2.0) -> dict[str, float]:
    """Time per drone-step at ``large`` over ``small`` drones, full stack and raw ``mj_step``, both swarms timed
    in the same alternating rounds (median of the per-round ratios)."""
    full_small, raw_small = _hovering(small, config)
    full_large, raw_large = _hovering(large, config)
    r = _round_rates({"full_small": full_small, "full_large": full_large, "raw_small": raw_small,
                      "raw_large": raw_large}, budget_s)
    per_drone = {k: np.asarray(v) * (small if k.endswith("small") else large) for k, v in r.items()}  # drone-steps/s

    def ratio(kind: str) -> float:
        return float(np.median(per_drone[f"{kind}_small"] / per_drone[f"{kind}_large"]))

    return {"small": small, "large": large, "full": ratio("full"), "raw": ratio("raw")}


def measure_mission(n: int = 50, seconds: float = 120.0) -> dict[str, float]:
    """The paper's mission (take-off, climb, aggregate, track; shepherding), timed without video.

    ``rtf`` counts physics + control (the swarm law, the flight stack, MuJoCo); ``rtf_all`` also counts the
    per-step collision check and the 10 Hz metrics. ``ratio`` is the wall time per physics step of the
    airborne flight over a raw ``mj_step`` of the same model: how far the whole loop is from the floor.
    """
    from herdsim.envs.flight import FlightMission, MissionConfig

    mission = FlightMission(MissionConfig(n_drones=n, seconds=seconds))
    start = time.perf_counter()
    log = mission.run()
    total = time.perf_counter() - start
    raw = measure(n, mission.swarm.config, budget_s=0.5)["raw"]
    rtf = log.summary["real_time_factor"]
    per_step = 1.0 / (rtf / mission.swarm.physics_dt)
    return {"n": n, "seconds": seconds, "rtf": rtf, "rtf_all": seconds / total, "ratio": per_step * raw,
            "components": log.summary["components_final"], "collisions": log.summary["collisions"]}


def summary(rows: list[dict[str, float]], mission: dict | None, scaling: dict | None) -> dict[str, float | None]:
    """The issue-11 ratios from one run (None where the run lacks the sizes): ``hover_50_over_raw`` (time per
    physics step of the stack hovering at N = 50 over raw ``mj_step``, target <= 1.3), ``per_drone_1000_over_50``
    (full stack, time per drone-step at N = 1000 over N = 50, both in the same rounds, target <= 1.2) with
    ``raw_per_drone_1000_over_50`` (MuJoCo alone) beside it, ``mission_over_raw`` (target <= 2.0)."""
    by_n = {r["n"]: r for r in rows}
    return {
        "hover_50_over_raw": by_n[50]["ratio"] if 50 in by_n else None,
        "per_drone_1000_over_50": scaling["full"] if scaling else None,
        "raw_per_drone_1000_over_50": scaling["raw"] if scaling else None,
        "mission_over_raw": mission["ratio"] if mission else None,
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (``herdsim perf flight``)."""
    parser = argparse.ArgumentParser(prog="herdsim perf flight", description=__doc__.split("\n\n")[0])
    parser.add_argument("--drones", type=int, nargs="+", default=list(DEFAULT_SIZES),
                        help="swarm sizes (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=1.0, help="timing budget per measurement (s)")
    parser.add_argument("--physics-dt", type=float, default=FlightConfig.physics_dt, help="MuJoCo timestep (s)")
    parser.add_argument("--integrator", default=FlightConfig.integrator, choices=("euler", "implicitfast", "rk4"))
    parser.add_argument("--mission", type=int, default=50, help="drones in the timed mission (0: skip it)")
    parser.add_argument("--mission-seconds", type=float, default=120.0, help="simulated length of the mission (s)")
    parser.add_argument("--json", metavar="PATH", help="also write the rows, the mission and the ratios here")
    args = parser.parse_args(argv)
    config = FlightConfig(physics_dt=args.physics_dt, integrator=args.integrator)
    said: list[str] = []
    warm_up_s = flight_kernels.warm_up(said.append)
    print(f"flight kernels {'compiled' if said else 'loaded from the cache'} in {warm_up_s:.2f} s\n")
    rows = run(tuple(args.drones), config, args.seconds)
    scaling = None
    if {50, 1000} <= set(args.drones):
        scaling = measure_scaling(50, 1000, config, 2.0 * args.seconds)
        print(f"\nper drone-step, N = 1000 over N = 50 (same rounds): full stack {scaling['full']:.2f}, "
              f"raw mj_step {scaling['raw']:.2f}")
    m = None
    if args.mission:
        m = measure_mission(args.mission, args.mission_seconds)
        print("\n| mission | real-time factor (physics + control) | incl. metrics and collision checks "
              "| time per physics step / raw mj_step | components | collisions |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| {m['n']} drones, {m['seconds']:.0f} s | {m['rtf']:.1f} | {m['rtf_all']:.1f} | {m['ratio']:.2f} "
              f"| {m['components']} | {m['collisions']} |")
    ratios = summary(rows, m, scaling)
    print("\n" + ", ".join(f"{k} = {v:.3f}" for k, v in ratios.items() if v is not None))
    if args.json:
        from herdsim.envs.io import write_json

        write_json(args.json, {"benchmark": "flight", "physics_dt": config.physics_dt, "integrator": config.integrator,
                               "kernels_warm_up_s": warm_up_s, "rows": rows, "scaling": scaling, "mission": m,
                               "ratios": ratios})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
