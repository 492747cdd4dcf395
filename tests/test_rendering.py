"""Offscreen rendering, GL backend selection, MP4 writing and frame scheduling."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import types

import mujoco
import numpy as np
import pytest

from herdsim.envs.render import rendering
from herdsim.envs.render.rendering import (
    BACKENDS,
    RenderingUnavailableError,
    SwarmRenderer,
    mujoco_renderer,
    probe_gl_backend,
    select_gl_backend,
    tracking_camera,
)
from herdsim.envs.render.video import FrameClock, VideoWriter, read_video

W, H = 320, 240
COLOURS = ["1 0 0 1", "0 1 0 1", "0 0 1 1", "1 1 0 1", "0 1 1 1", "1 0 1 1"]


def scene_xml(positions: np.ndarray, half_size: float = 0.4) -> str:
    """Floor, light, cameras "top" and "chase", one free-jointed box per row of ``positions``."""
    bodies = "".join(
        f'<body name="box{i}" pos="{x:.3f} {y:.3f} {z:.3f}"><freejoint/>'
        f'<geom name="box{i}" type="box" size="{half_size} {half_size} {half_size}" '
        f'rgba="{COLOURS[i % len(COLOURS)]}"/></body>'
        for i, (x, y, z) in enumerate(positions)
    )
    return f"""
    <mujoco>
      <visual><global offwidth="{W}" offheight="{H}"/></visual>
      <worldbody>
        <light pos="0 0 30" dir="0 0 -1" directional="true"/>
        <geom name="floor" type="plane" size="40 40 0.1" rgba="0.5 0.5 0.5 1"/>
        <camera name="top" pos="0 0 12" xyaxes="1 0 0 0 1 0"/>
        <camera name="chase" pos="0 -12 5" xyaxes="1 0 0 0 0.38 0.92"/>
        {bodies}
      </worldbody>
    </mujoco>"""


@pytest.fixture(scope="module")
def small_scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    ring = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    positions = np.column_stack([3 * np.cos(ring), 3 * np.sin(ring), np.full(6, 1.0)])
    model = mujoco.MjModel.from_xml_string(scene_xml(positions))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _renderer_or_skip(model: mujoco.MjModel, **kwargs) -> SwarmRenderer:
    """A renderer; skip only if no backend works here (a wrong import order must fail, not skip)."""
    try:
        return SwarmRenderer(model, W, H, **kwargs)
    except RenderingUnavailableError as err:
        if any(probe_gl_backend(b) is None for b in BACKENDS):
            raise
        pytest.skip(f"no headless OpenGL backend on this machine: {err}")


@pytest.fixture(scope="module")
def renderer(small_scene):
    model, _ = small_scene
    with _renderer_or_skip(model, camera="top") as r:
        yield r


# --- rendering ------------------------------------------------------------------------------------------


def test_frames_have_content_and_views_differ(renderer, small_scene):
    _, data = small_scene
    top, chase = renderer.render(data), renderer.render(data, "chase")
    assert top.shape == chase.shape == (H, W, 3)
    assert top.dtype == chase.dtype == np.uint8
    assert top.std() > 15 and chase.std() > 15  # boxes on a floor, not a blank frame
    assert np.abs(top.astype(int) - chase.astype(int)).mean() > 10
    # The top camera sees the red box at +x right of centre: a strongly red pixel exists there.
    red = (top[..., 0] > 150) & (top[..., 1] < 80) & (top[..., 2] < 80)
    assert red[:, W // 2:].sum() > 20 and red[:, : W // 2].sum() == 0


def test_render_returns_a_fresh_array_that_follows_the_state(renderer, small_scene):
    model, data = small_scene
    first, second = renderer.render(data), renderer.render(data)
    assert not np.shares_memory(first, second)
    np.testing.assert_array_equal(first, second)  # same state, same picture
    first[:] = 0
    assert second.std() > 15
    moved = mujoco.MjData(model)
    moved.qpos[:3] = [0.0, 0.0, 1.0]  # box0 from +x onto the centre
    mujoco.mj_forward(model, moved)
    assert np.abs(renderer.render(moved).astype(int) - second.astype(int)).max() > 100


def test_probing_while_a_renderer_is_open_keeps_it_working(renderer, small_scene):
    _, data = small_scene
    before = renderer.render(data)
    for backend in BACKENDS:
        probe_gl_backend(backend)  # must not terminate the EGL display mujoco is using
    np.testing.assert_array_equal(renderer.render(data), before)


def test_cameras_by_name_and_id_agree_and_unknown_names_are_listed(renderer, small_scene):
    model, data = small_scene
    by_id = renderer.render(data, model.camera("chase").id)
    np.testing.assert_array_equal(renderer.render(data, "chase"), by_id)
    with pytest.raises(ValueError, match=r"'side' is not in the model; its cameras are \['top', 'chase'\]"):
        renderer.render(data, "side")
    with pytest.raises(ValueError, match=r"an id in \[-1, 2\)"):
        SwarmRenderer(model, W, H, camera=5)


def test_fast_preset_turns_off_shadows_and_reflections(renderer, small_scene):
    flags = renderer.scene.flags
    assert flags[mujoco.mjtRndFlag.mjRND_SHADOW] == 0 and flags[mujoco.mjtRndFlag.mjRND_REFLECTION] == 0
    model, _ = small_scene
    assert model.vis.quality.offsamples == 4  # multisampling off for the renderer only; model untouched


def test_too_large_image_names_the_global_offwidth_offheight_to_set(small_scene):
    model, _ = small_scene
    with pytest.raises(ValueError, match=r'<global offwidth="1920" offheight="1080"/>'):
        SwarmRenderer(model, 1920, 1080)


def test_closed_renderer_refuses_to_render(small_scene):
    model, data = small_scene
    r = _renderer_or_skip(model)
    r.close()
    r.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        r.render(data)


def _ndc(model: mujoco.MjModel, data: mujoco.MjData, camera: mujoco.MjvCamera, points: np.ndarray,
         aspect: float) -> np.ndarray:
    """``(n, 2)`` normalised image coordinates (|.| <= 1 in frame) of ``points`` through MuJoCo's own camera."""
    scene = mujoco.MjvScene(model, maxgeom=1000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
    eye = scene.camera[0]  # the left eye; the centre is midway between the two (ipd apart)
    forward, up = np.array(eye.forward), np.array(eye.up)
    right = np.cross(forward, up)
    v = points - (np.array(scene.camera[0].pos) + np.array(scene.camera[1].pos)) / 2
    depth = v @ forward
    assert (depth > eye.frustum_near).all()
    half_height = (eye.frustum_top - eye.frustum_bottom) / 2 / eye.frustum_near
    return np.column_stack([(v @ right) / depth / (half_height * aspect), (v @ up) / depth / half_height])


def test_fitted_distance_puts_the_outermost_drone_exactly_at_the_fill_edge():
    rng = np.random.default_rng(1)
    positions = rng.uniform([-15, -5, 1], [15, 5, 9], size=(50, 3))
    model = mujoco.MjModel.from_xml_string(scene_xml(positions[:1]))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for azimuth, elevation in [(90.0, -35.0), (30.0, -60.0), (200.0, -10.0)]:
        camera = tracking_camera(positions, elevation=elevation, azimuth=azimuth, fovy=model.vis.global_.fovy,
                                 aspect=4 / 3, fill=0.9, padding=0.0)
        ndc = _ndc(model, data, camera, positions, aspect=4 / 3)
        assert np.abs(ndc).max() == pytest.approx(0.9, abs=1e-6)


def test_tracking_camera_keeps_fifty_bodies_spread_over_30_m_in_frame():
    gx, gy = np.meshgrid(np.linspace(-15, 15, 10), np.linspace(-7.5, 7.5, 5))
    rng = np.random.default_rng(0)
    positions = np.column_stack([gx.ravel() + 12.0, gy.ravel() - 20.0, rng.uniform(2.0, 8.0, 50)])
    model = mujoco.MjModel.from_xml_string(scene_xml(positions, half_size=0.3))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with _renderer_or_skip(model) as r:
        camera = r.tracking_camera(data.xpos[1:])
    bodies = data.xpos[1:]
    np.testing.assert_allclose(camera.lookat, (bodies.min(axis=0) + bodies.max(axis=0)) / 2)
    np.testing.assert_allclose(camera.lookat[:2], [12.0, -20.0])
    model.vis.quality.offsamples = 0  # segmentation ids must not be blended by multisampling
    seg_renderer = mujoco_renderer(model, H, W)
    try:
        seg_renderer.enable_segmentation_rendering()
        seg_renderer.update_scene(data, camera)
        seg = seg_renderer.render()
    finally:
        seg_renderer.close()
    box_ids = {model.geom(f"box{i}").id for i in range(50)}
    is_geom = seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
    assert box_ids <= set(np.unique(seg[..., 0][is_geom]).tolist())  # every box is visible
    cols = np.flatnonzero(np.isin(seg[..., 0], list(box_ids)).any(axis=0))
    assert cols.max() - cols.min() > 0.75 * W  # and the swarm fills the frame, not a dot in the distance


def test_tracking_camera_warns_when_the_far_clip_plane_cuts_the_swarm(renderer, small_scene, caplog):
    model, _ = small_scene
    saved = model.stat.extent
    model.stat.extent = 1.0  # far plane at zfar * extent = 50 m
    try:
        renderer.tracking_camera(np.array([[-100.0, 0.0, 1.0], [100.0, 0.0, 1.0]]))
    finally:
        model.stat.extent = saved
    assert "far clip plane is at 50.0 m" in caplog.text


def test_tracking_camera_rejects_bad_positions():
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        tracking_camera(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        tracking_camera(np.array([[0.0, 0.0, np.nan]]))


# --- backend selection ----------------------------------------------------------------------------------


def test_no_backend_error_names_packages_pyopengl_and_mujoco_gl(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(rendering, "_CHOSEN", [])  # a process that has not rendered yet
    monkeypatch.setitem(rendering._PROBES, "egl", lambda: "libEGL.so.1 could not be loaded")
    monkeypatch.setitem(rendering._PROBES, "osmesa", lambda: "libOSMesa.so.8 could not be loaded")
    with pytest.raises(RenderingUnavailableError) as info:
        select_gl_backend()
    message = str(info.value)
    for needle in ("apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0",
                   "apt-get install libosmesa6", "pip install pyopengl", "MUJOCO_GL=egl", "MUJOCO_GL=osmesa",
                   "egl: libEGL.so.1 could not be loaded", "osmesa: libOSMesa.so.8 could not be loaded"):
        assert needle in message
    # A renderer raises the same error, and nothing is chosen or written to the environment.
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    with pytest.raises(RenderingUnavailableError, match="apt-get install libosmesa6"):
        SwarmRenderer(model, 64, 48, camera=-1)
    assert rendering.active_gl_backend() is None and "MUJOCO_GL" not in os.environ


class _FakeContext:
    """Stands in for a backend's ``GLContext`` class."""


def test_first_render_falls_back_from_egl_to_osmesa_and_sets_mujoco_gl(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(rendering, "_CHOSEN", [])
    monkeypatch.setitem(sys.modules, "fake_osmesa", types.SimpleNamespace(GLContext=_FakeContext))
    monkeypatch.setitem(rendering._HEADLESS_CONTEXTS, "osmesa", "fake_osmesa")
    probes = []
    monkeypatch.setitem(rendering._PROBES, "egl", lambda: probes.append("egl") or "no EGL device")
    monkeypatch.setitem(rendering._PROBES, "osmesa", lambda: probes.append("osmesa"))
    assert rendering._choose_gl_context() == ("osmesa", _FakeContext)
    assert os.environ["MUJOCO_GL"] == "osmesa" and rendering.active_gl_backend() == "osmesa"
    assert rendering._choose_gl_context() == ("osmesa", _FakeContext) and probes == ["egl", "osmesa"]  # once


def test_user_mujoco_gl_wins_without_probing(monkeypatch):
    def fail():
        raise AssertionError("probed although MUJOCO_GL was set")

    monkeypatch.setenv("MUJOCO_GL", " OSMesa ")
    monkeypatch.setitem(rendering._PROBES, "egl", fail)
    monkeypatch.setitem(rendering._PROBES, "osmesa", fail)
    assert select_gl_backend() == "osmesa"


def test_probe_rejects_unknown_backend():
    with pytest.raises(ValueError, match="'glx' is invalid"):
        probe_gl_backend("glx")


def _python(code: str, env_update: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh headless interpreter: no GL variables, no display, plus ``env_update``."""
    dropped = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
    env = {k: v for k, v in os.environ.items() if k not in dropped} | env_update
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True,
                          text=True, timeout=120)


_RENDER_ONE = """
    import os
    import herdsim.envs
    from herdsim.envs.render.rendering import SwarmRenderer, active_gl_backend
    assert active_gl_backend() is None and "MUJOCO_GL" not in os.environ or os.environ["MUJOCO_GL"]
    import mujoco
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 3"/>'
        '<geom type="plane" size="2 2 .1"/><geom type="box" size=".3 .3 .3" pos="0 0 .3" rgba="1 0 0 1"/>'
        '</worldbody></mujoco>')
    d = mujoco.MjData(m); mujoco.mj_forward(m, d)
    with SwarmRenderer(m, 64, 48, camera=-1) as r:
        print(os.environ["MUJOCO_GL"], active_gl_backend(), round(float(r.render(d).std()), 1))
    left_open = SwarmRenderer(m, 64, 48, camera=-1)  # freed at exit without noise
"""


def test_backend_is_chosen_at_the_first_render_in_a_fresh_process():
    if all(probe_gl_backend(b) is not None for b in BACKENDS):
        pytest.skip("no headless OpenGL backend on this machine")
    out = _python(_RENDER_ONE, {})
    assert out.returncode == 0, out.stderr
    chosen, active, std = out.stdout.split()
    first_working = next(b for b in BACKENDS if probe_gl_backend(b) is None)
    assert chosen == active == first_working and float(std) > 10


@pytest.mark.parametrize("backend", BACKENDS)
def test_each_available_backend_renders(backend):
    out = _python(_RENDER_ONE, {"MUJOCO_GL": backend})
    if out.returncode != 0 and "RenderingUnavailableError" in out.stderr:
        pytest.skip(f"{backend} unavailable here: {out.stderr.strip().splitlines()[-1]}")
    assert out.returncode == 0, out.stderr
    chosen, active, std = out.stdout.split()
    assert chosen == active == backend and float(std) > 10
    assert "Exception ignored" not in out.stderr, out.stderr


def test_mujoco_and_dm_control_imported_first_still_render():
    """mujoco bound GLFW at import (no display); the first render still picks a headless backend."""
    if all(probe_gl_backend(b) is not None for b in BACKENDS):
        pytest.skip("no headless OpenGL backend on this machine")
    out = _python("import mujoco, dm_control.mjcf\n" + textwrap.dedent(_RENDER_ONE), {})
    assert out.returncode == 0, out.stderr
    chosen, active, std = out.stdout.split()
    assert chosen == active == next(b for b in BACKENDS if probe_gl_backend(b) is None) and float(std) > 10


# --- video ----------------------------------------------------------------------------------------------


def _colour_frames(n: int, height: int = 48, width: int = 64) -> np.ndarray:
    """``(n, height, width, 3)`` frames, frame k a flat grey of level 20 + 10 k."""
    levels = (20 + 10 * np.arange(n)).astype(np.uint8)
    return np.broadcast_to(levels[:, None, None, None], (n, height, width, 3)).copy()


def test_mp4_round_trip_keeps_frame_count_size_fps_and_content(tmp_path):
    frames = _colour_frames(12)
    path = tmp_path / "clip.mp4"
    with VideoWriter(path, fps=25) as writer:
        for frame in frames:
            writer.append(frame)
    decoded, fps = read_video(path)
    assert decoded.shape == (12, 48, 64, 3) and decoded.dtype == np.uint8
    assert fps == pytest.approx(25.0)
    np.testing.assert_allclose(decoded.mean(axis=(1, 2, 3)), frames.mean(axis=(1, 2, 3)), atol=3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4"]  # no temporary file left
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_odd_frames_are_padded_to_even_or_refused(tmp_path):
    with VideoWriter(tmp_path / "odd.mp4") as writer:
        for frame in _colour_frames(3, 47, 63):
            writer.append(frame)
    assert read_video(tmp_path / "odd.mp4")[0].shape == (3, 48, 64, 3)
    with pytest.raises(ValueError, match="odd"), VideoWriter(tmp_path / "strict.mp4", pad_to_even=False) as w:
        w.append(_colour_frames(1, 47, 63)[0])
    assert not (tmp_path / "strict.mp4").exists()


def test_exception_inside_with_leaves_no_file_and_keeps_the_old_one(tmp_path):
    path = tmp_path / "run.mp4"
    with pytest.raises(KeyError), VideoWriter(path) as writer:
        writer.append(_colour_frames(1)[0])
        raise KeyError("simulation crashed")
    assert list(tmp_path.iterdir()) == []
    with VideoWriter(path) as writer:
        for frame in _colour_frames(4):
            writer.append(frame)
    with pytest.raises(KeyError), VideoWriter(path) as writer:
        for frame in _colour_frames(9):
            writer.append(frame)
        raise KeyError("crash during the second run")
    assert read_video(path)[0].shape[0] == 4  # the previous complete video is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["run.mp4"]


def test_unwritable_paths_fail_at_construction_naming_the_path(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    cases = [(blocker / "v.mp4", NotADirectoryError), (tmp_path / "missing" / "v.mp4", FileNotFoundError),
             (tmp_path, IsADirectoryError)]
    for path, error in cases:
        with pytest.raises(error, match=f"cannot write video {path}"):
            VideoWriter(path)
    with pytest.raises(ValueError, match="suffix"):
        VideoWriter(tmp_path / "v.gif")
    with pytest.raises(ValueError, match=r"VideoWriter\.fps"):
        VideoWriter(tmp_path / "v.mp4", fps=0)


def test_ffmpeg_failure_and_empty_video_raise_and_leave_no_file(tmp_path):
    with pytest.raises(RuntimeError, match="ffmpeg"), VideoWriter(tmp_path / "bad.mp4", preset="junk") as w:
        for frame in _colour_frames(5):
            w.append(frame)
    with pytest.raises(RuntimeError, match="no frames"), VideoWriter(tmp_path / "empty.mp4"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_frame_sizes_and_types_are_checked(tmp_path):
    with VideoWriter(tmp_path / "v.mp4") as writer:
        with pytest.raises(ValueError, match="uint8"):
            writer.append(np.zeros((48, 64, 3), dtype=np.float32))
        writer.append(_colour_frames(1)[0])
        with pytest.raises(ValueError, match="differs from the first frame"):
            writer.append(_colour_frames(1, 32, 32)[0])


# --- frame schedule -------------------------------------------------------------------------------------


def test_frame_clock_gives_real_time_video_at_fractional_steps_per_frame():
    clock = FrameClock(sim_dt=0.002, fps=30)
    steps = clock.steps(1000)  # 2 s of simulation
    assert len(steps) == 61 and steps[0] == 0 and steps[-1] == 1000
    assert set(np.diff(steps).tolist()) == {16, 17}
    np.testing.assert_allclose(steps * 0.002, np.arange(61) / 30, atol=0.001 + 1e-12)
    assert [k for k in range(1001) if clock.due(k)] == steps.tolist()
    assert FrameClock(sim_dt=0.01, fps=100).steps(5).tolist() == [0, 1, 2, 3, 4, 5]


def test_frame_clock_validates():
    with pytest.raises(ValueError, match=r"FrameClock\.fps"):
        FrameClock(sim_dt=0.01, fps=200)
    with pytest.raises(ValueError, match=r"FrameClock\.sim_dt"):
        FrameClock(sim_dt=0.0)


def test_simulation_to_mp4_renders_only_scheduled_steps(tmp_path, small_scene):
    model, _ = small_scene
    data = mujoco.MjData(model)
    clock, n_steps = FrameClock(sim_dt=model.opt.timestep, fps=30), 250  # 0.5 s of falling boxes
    path = tmp_path / "fall.mp4"
    with _renderer_or_skip(model, camera="chase") as r, VideoWriter(path, fps=clock.fps) as writer:
        for step in range(n_steps + 1):
            if clock.due(step):
                writer.append(r.render(data))
            mujoco.mj_step(model, data)
    frames, fps = read_video(path)
    assert frames.shape == (len(clock.steps(n_steps)), H, W, 3) == (16, H, W, 3)
    assert fps == pytest.approx(30.0)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).max() > 60  # the boxes fell
