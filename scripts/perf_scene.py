"""``herdsim perf scene``: time to build the N-drone MuJoCo scene, cold (empty scene cache) and warm.

    herdsim perf scene                      # N = 50, 200, 1000, old and new method side by side
    python -m herdsim.scripts.perf_scene --drones 50 200 --json scene.json

Every measurement is a fresh Python process (``herdsim.envs.physics.quadrotor`` imported first, its import time
reported apart) with ``HERDSIM_CACHE`` set to a new empty folder for the cold build; the warm build is a
second fresh process on the folder the cold one filled. The methods, in the same run:

* ``old``: what herdsim did before issue 11, copied here as the baseline: ``dm_control.mjcf`` attaches the
  robot file N times (:func:`herdsim.envs.physics.quadrotor.compose_mjcf`), the XML is cached, and every build
  compiles it (``MjModel.from_xml_string``);
* ``new``: :func:`herdsim.envs.physics.quadrotor.build_model`: dm_control composes the arena with one drone, the
  drone's elements are replicated in the XML tree (:func:`~herdsim.envs.physics.quadrotor.replicate_drones`), MuJoCo
  compiles it once and the compiled model is cached as ``.mjb``, which a warm build loads;
* ``mjspec`` (only with ``--methods``, for the record): N ``mujoco.MjSpec.attach`` calls, chunked
  (:func:`_mjspec_build`); the same model, no cache.

Columns: cold and warm build seconds of each method, the cold speed-up, the part of the new cold build
spent composing the XML (dm_control + replication; the rest is MuJoCo's compiler and writing the cache),
and the import time of ``herdsim.envs.physics.quadrotor``. Wall-clock on a possibly shared machine; ``--json
PATH`` writes every row with named fields.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import mujoco

DEFAULT_SIZES = (50, 200, 1000)
METHODS = ("old", "new", "mjspec")


def _old_build(n: int) -> None:
    """The scene build before issue 11: compose N attachments with dm_control, cache the XML, compile it."""
    import hashlib
    from pathlib import Path

    from herdsim.envs.physics import quadrotor

    path = Path(quadrotor.cache_dir()) / f"old_scene_{n}_{hashlib.sha256(str(n).encode()).hexdigest()[:8]}.xml"
    if path.exists():
        xml = path.read_text()
    else:
        xml = quadrotor.compose_mjcf(n).to_xml_string()
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(xml)
    mujoco.MjModel.from_xml_string(xml)


def _mjspec_build(n: int, chunk: int = 32) -> mujoco.MjModel:
    """The best MuJoCo-model-editing variant measured (not used by herdsim): dm_control prepares the arena and
    the robot, ``mujoco.MjSpec.attach`` attaches N fresh copies of the robot under ``drone_<k>/``.

    One attach per drone into the scene grows superlinearly in MuJoCo 4.1 (1000 drones: ~105 s attaching,
    ~58 s compiling), so the drones go into sub-specs of ``chunk`` drones, attached under the prefix
    ``drone_`` (the drones' own prefixes are ``<k>/``), and the spec is copied before compiling (compiling
    the spec with its attachments costs ~4x more). No cache: warm = cold."""
    from dm_control import mjcf

    from herdsim.assets import asset_path
    from herdsim.envs.physics import quadrotor

    arena = mjcf.from_path(str(asset_path("scene.xml")))
    arena.compiler.fusestatic = True
    drone = mjcf.from_path(str(asset_path("quad/quad.xml")))
    drone.find("joint", quadrotor.FRAME_JOINT).remove()
    drone.find("body", "quad").pos = None
    hover = drone.find("key", "hover")
    robot_hover = hover.qpos
    hover.remove()
    robot_xml = drone.to_xml_string()
    spec = mujoco.MjSpec.from_string(arena.to_xml_string())
    for start in range(0, n, chunk):
        part = mujoco.MjSpec()
        for k in range(start, min(n, start + chunk)):
            body = part.worldbody.add_body(name=f"{k}/")
            body.add_freejoint(name=f"{k}/{quadrotor.FRAME_JOINT}/")
            part.attach(mujoco.MjSpec.from_string(robot_xml), prefix=f"{k}/", frame=body.add_frame())
        spec.attach(part, prefix="drone_", frame=spec.worldbody.add_frame())
    spec.add_key(name="hover", qpos=quadrotor.hover_grid(robot_hover, n))
    return spec.copy().compile()


def _child(method: str, n: int) -> None:
    """Run in the measuring process: print one JSON line of seconds."""
    start = time.perf_counter()
    from herdsim.envs.physics import quadrotor

    imported = time.perf_counter()
    compose = [0.0]
    if method == "new":
        scene_xml = quadrotor.scene_xml

        def timed(n_drones: int) -> str:
            t = time.perf_counter()
            try:
                return scene_xml(n_drones)
            finally:
                compose[0] += time.perf_counter() - t

        quadrotor.scene_xml = timed  # _compiled calls it by its module name
        t = time.perf_counter()
        quadrotor.build_model(n)
    else:
        t = time.perf_counter()
        (_old_build if method == "old" else _mjspec_build)(n)
    print(json.dumps({"import_s": imported - start, "build_s": time.perf_counter() - t, "compose_s": compose[0]}))


def _run_child(method: str, n: int, cache: str) -> dict[str, float]:
    env = {**os.environ, "HERDSIM_CACHE": cache}
    run = subprocess.run([sys.executable, "-m", "herdsim.scripts.perf_scene", "--child", method, str(n)],
                         env=env, capture_output=True, text=True)
    if run.returncode:
        raise RuntimeError(f"the {method} build of {n} drones failed:\n{run.stderr[-3000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def measure(n: int, methods: tuple[str, ...] = ("old", "new")) -> dict[str, float]:
    """One row: cold and warm build seconds of each method for ``n`` drones, each in a fresh process."""
    row: dict[str, float] = {"n_drones": n}
    for method in methods:
        with tempfile.TemporaryDirectory(prefix="herdsim-perf-scene-") as cache:
            cold = _run_child(method, n, cache)
            warm = _run_child(method, n, cache)
        row[f"{method}_cold_s"] = cold["build_s"]
        row[f"{method}_warm_s"] = warm["build_s"]
        row["import_s"] = cold["import_s"]
        if method == "new":
            row["new_cold_compose_s"] = cold["compose_s"]
    if {"old", "new"} <= set(methods):
        row["cold_speedup"] = row["old_cold_s"] / row["new_cold_s"]
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="herdsim perf scene", description=__doc__.split("\n\n")[0])
    parser.add_argument("--drones", type=int, nargs="+", default=list(DEFAULT_SIZES), metavar="N",
                        help=f"swarm sizes (default {' '.join(map(str, DEFAULT_SIZES))})")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=["old", "new"],
                        help="what to time (default old new; mjspec: MjSpec.attach, for the record)")
    parser.add_argument("--json", metavar="PATH", help="also write every row, with named fields, to this file")
    parser.add_argument("--child", nargs=2, metavar=("METHOD", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(args.child[0], int(args.child[1]))
        return 0
    if min(args.drones) < 1:
        parser.error("--drones: every N must be at least 1")
    methods = tuple(m for m in METHODS if m in args.methods)
    columns = [f"{m} cold s" for m in methods] + [f"{m} warm s" for m in methods]
    columns += ["cold speed-up"] * ({"old", "new"} <= set(methods)) + ["new cold: compose s"] * ("new" in methods)
    print("| N | " + " | ".join(columns) + " | import s |")
    print("|---:|" + "---:|" * (len(columns) + 1))
    rows = []
    for n in args.drones:
        r = measure(n, methods)
        rows.append(r)
        cells = [f"{r[f'{m}_cold_s']:.2f}" for m in methods] + [f"{r[f'{m}_warm_s']:.3f}" for m in methods]
        if "cold_speedup" in r:
            cells.append(f"{r['cold_speedup']:.0f}x")
        if "new" in methods:
            cells.append(f"{r['new_cold_compose_s']:.2f}")
        print(f"| {n} | " + " | ".join(cells) + f" | {r['import_s']:.2f} |", flush=True)
    if args.json:
        from herdsim.envs.io import write_json

        write_json(args.json, {"benchmark": "scene", "methods": list(methods), "python": sys.version.split()[0],
                               "mujoco": mujoco.__version__, "rows": rows})
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
