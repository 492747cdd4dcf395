"""Figures in the paper's style, drawn from saved runs with matplotlib (Agg, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from herdsim.envs.io import atomic_path
from herdsim.envs.study import Trajectory

HERDING_COLOUR, HERDED_COLOUR = "tab:blue", "tab:green"
METHOD_COLOURS = {"shepherding": "tab:red", "olfati": "tab:purple", "olfati2": "tab:pink",
                  "earlier_law": "tab:orange"}
METRIC_LABELS = {"m1": "M1 uniformity [m]", "m2": "M2 radius [m]", "m3": "M3 polarisation",
                 "components": "components"}


def save(fig: plt.Figure, path: Path) -> str:
    """Save ``fig`` atomically as PNG and close it; returns the path as a string."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return str(path)


def draw_swarm(ax: plt.Axes, traj: Trajectory, *, trail_every: int = 5, body_radius: float = 1.5) -> None:
    """Trajectories (thin grey) and final positions (discs of the body radius, coloured by role)."""
    pos = traj.positions
    ax.plot(pos[::trail_every, :, 0], pos[::trail_every, :, 1], color="0.75", lw=0.4, zorder=1)
    final = pos[-1]
    colours = HERDED_COLOUR if traj.herding is None else np.where(traj.herding[-1], HERDING_COLOUR, HERDED_COLOUR)
    ax.scatter(final[:, 0], final[:, 1], s=12, c=colours, zorder=3, linewidths=0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.tick_params(labelsize=6)


def fig3a(runs: dict, cases: list[str], methods: list[str], labels: dict[str, str]) -> plt.Figure:
    fig, axes = plt.subplots(len(methods), len(cases), figsize=(3.2 * len(cases), 3.0 * len(methods)),
                             squeeze=False, layout="constrained")
    for r, method in enumerate(methods):
        for c, case in enumerate(cases):
            ax = axes[r, c]
            traj = runs.get((case, method))
            if traj is None:
                ax.axis("off")
                continue
            draw_swarm(ax, traj)
            comps = int(traj.metrics["components"][-1])
            ax.set_title(f"{case}, {labels[method]}\nn={traj.positions.shape[1]}, {comps} component(s)", fontsize=7)
    fig.suptitle("Fig. 3(a) reconstructed: final configurations and trajectories", fontsize=9)
    return fig


def fig3b(runs: dict, cases: list[str], methods: list[str], labels: dict[str, str]) -> plt.Figure:
    keys = list(METRIC_LABELS)
    fig, axes = plt.subplots(len(keys), len(cases), figsize=(3.2 * len(cases), 2.0 * len(keys)),
                             squeeze=False, layout="constrained")
    for c, case in enumerate(cases):
        for r, key in enumerate(keys):
            ax = axes[r, c]
            for method in methods:
                traj = runs.get((case, method))
                if traj is not None:
                    ax.plot(traj.times, traj.metrics[key], color=METHOD_COLOURS.get(method), lw=0.9,
                            label=labels[method])
            ax.set_ylabel(METRIC_LABELS[key], fontsize=7)
            ax.tick_params(labelsize=6)
            if r == 0:
                ax.set_title(case, fontsize=8)
            if r == len(keys) - 1:
                ax.set_xlabel("t [s]", fontsize=7)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Fig. 3(b) reconstructed: performance metrics", fontsize=9)
    return fig


def fig3c(runs: dict, cases: list[str]) -> plt.Figure:
    fig, axes = plt.subplots(1, 2, figsize=(8, 3), layout="constrained")
    for case in cases:
        traj = runs.get((case, "shepherding"))
        if traj is None:
            continue
        axes[0].semilogy(traj.times, np.maximum(traj.metrics["negotiation_pos_error"], 1e-6), label=case, lw=0.9)
        axes[1].semilogy(traj.times, np.maximum(traj.metrics["negotiation_vel_error"], 1e-6), label=case, lw=0.9)
    axes[0].set_ylabel("max ‖p̂_i − mean p_i(0)‖ [m]")
    axes[1].set_ylabel("max ‖v̂_i‖ [m/s]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 3(c) reconstructed: negotiation errors of the shepherding scheme", fontsize=9)
    return fig


def fig4(traj: Trajectory) -> plt.Figure:
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), layout="constrained")
    ax = axes[0]
    draw_swarm(ax, traj, trail_every=10)
    centre = traj.p_hat.mean(axis=1) if traj.p_hat is not None else traj.positions.mean(axis=1)
    ax.plot(centre[:, 0], centre[:, 1], "k--", lw=1.0, label="negotiated centre")
    ax.set_title("(a) trajectories; blue herding, green herded", fontsize=8)
    ax.legend(fontsize=7)
    ax = axes[1]
    ax.semilogy(traj.times, np.maximum(traj.metrics["negotiation_pos_error"], 1e-6), label="max ‖p̂_i − p_t‖ [m]")
    ax.semilogy(traj.times, np.maximum(traj.metrics["negotiation_vel_error"], 1e-6), label="max ‖v̂_i − v_t‖ [m/s]")
    ax.set_xlabel("t [s]")
    ax.set_title("(b) negotiation errors", fontsize=8)
    ax.legend(fontsize=7)
    ax = axes[2]
    for key in ("m1", "m2", "m3"):
        ax.plot(traj.times, traj.metrics[key], label=METRIC_LABELS[key], lw=0.9)
    ax.set_xlabel("t [s]")
    ax.set_title("(c) metrics", fontsize=8)
    ax.legend(fontsize=7)
    fig.suptitle("Fig. 4 reconstructed: tracking a moving virtual centre with 1/5 informed robots", fontsize=9)
    return fig


def draw_repro(out: Path, rows: list[dict], runs: dict[tuple[str, str], Trajectory]) -> list[str]:
    """All reproduction figures for the runs in ``rows`` (their trajectories ``runs``, keyed by (case,
    method)), written to ``out``; returns the written paths."""
    labels = {r["method"]: r["label"] for r in rows}
    fig3_rows = [r for r in rows if r["case"] != "track"]
    cases = list(dict.fromkeys(r["case"] for r in fig3_rows))
    methods = list(dict.fromkeys(r["method"] for r in fig3_rows))
    written = []
    if fig3_rows:
        written.append(save(fig3a(runs, cases, methods, labels), out / "fig3a_configurations.png"))
        written.append(save(fig3b(runs, cases, methods, labels), out / "fig3b_metrics.png"))
        if "shepherding" in methods:
            written.append(save(fig3c(runs, cases), out / "fig3c_negotiation.png"))
    if ("track", "shepherding") in runs:
        written.append(save(fig4(runs[("track", "shepherding")]), out / "fig4_tracking.png"))
    return written


def draw_flight(out: Path, log, config) -> list[str]:
    """Top view, metrics and altitude of a :class:`herdsim.envs.flight.FlightLog`; returns the paths."""
    t = np.array(log.times)
    pos = np.stack(log.positions)
    written = []
    fig, ax = plt.subplots(figsize=(7, 6), layout="constrained")
    ax.plot(pos[:, :, 0], pos[:, :, 1], color="0.7", lw=0.4)
    ax.scatter(pos[0, :, 0], pos[0, :, 1], s=8, c="0.4", label="take-off")
    ax.scatter(pos[-1, :, 0], pos[-1, :, 1], s=10, c=HERDED_COLOUR, label="final")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.legend(fontsize=7)
    ax.set_title(f"{config.n_drones} quadrotors, {config.controller}: top view", fontsize=9)
    written.append(save(fig, out / "flight_topview.png"))

    keys = [("m1", "M1 uniformity [m]"), ("m2", "M2 radius [m]"), ("m3", "M3 polarisation"),
            ("components", "components"), ("tracking_error", "‖centroid − p_t‖ [m]"),
            ("min_distance_3d", "min distance [m]")]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 1.6 * len(keys)), sharex=True, layout="constrained")
    for ax, (key, label) in zip(axes, keys, strict=True):
        ax.plot(t, log.series(key), lw=0.9)
        ax.set_ylabel(label, fontsize=7)
        for edge in (config.climb_end, config.track_start):
            if np.isfinite(edge):
                ax.axvline(edge, color="0.6", ls=":", lw=0.8)
    axes[-1].axhline(config.collision_distance, color="tab:red", ls="--", lw=0.8)
    axes[-1].set_xlabel("t [s] (dotted: swarm law on, reference moving)")
    written.append(save(fig, out / "flight_metrics.png"))

    fig, ax = plt.subplots(figsize=(7, 3), layout="constrained")
    ax.fill_between(t, log.series("altitude_min"), log.series("altitude_max"), alpha=0.3, label="min–max")
    ax.plot(t, log.series("altitude_mean"), lw=1.0, label="mean")
    ax.axhline(config.altitude, color="0.5", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("altitude [m]")
    ax.legend(fontsize=7)
    written.append(save(fig, out / "flight_altitude.png"))
    return written
