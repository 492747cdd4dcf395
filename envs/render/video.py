"""Write simulation frames to an H.264 MP4 with the ffmpeg binary that imageio-ffmpeg ships.

::

    clock = FrameClock(sim_dt=0.002, fps=30)
    with SwarmRenderer(model) as renderer, VideoWriter("results/fly.mp4", fps=clock.fps) as video:
        for step in range(n_steps + 1):
            if clock.due(step):
                video.append(renderer.render(data))
            mujoco.mj_step(model, data)

The file appears only when the writer closes without an error: frames go to a hidden temporary file in
the same directory, renamed over ``path`` on success (atomic on POSIX) and deleted on failure, so a
crashed run never leaves a truncated video under the final name. Writability is checked when the writer
is constructed, before any rendering.
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import imageio_ffmpeg
import numpy as np

from herdsim.controllers.base import check_range

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov")


class VideoWriter:
    """Context manager that encodes RGB frames to H.264 (libx264, yuv420p).

    Args:
        path: output file; its directory must exist and be writable; suffix one of :data:`VIDEO_SUFFIXES`.
        fps: playback frame rate (frames per second of video), > 0.
        crf: x264 constant rate factor, 0 (lossless) to 51 (worst); 23 is x264's default.
        preset: x264 speed/size preset (``"ultrafast"`` ... ``"veryslow"``).
        pad_to_even: yuv420p needs even width and height; True pads odd frames by one edge row/column,
            False raises ``ValueError`` on an odd frame.

    Attributes:
        path: the final output path.
        fps: playback frame rate.
        n_frames: frames appended so far.

    Raises:
        ValueError: bad ``fps``/``crf``/suffix.
        PermissionError, FileNotFoundError, NotADirectoryError, IsADirectoryError, OSError: ``path``
            cannot be written; the message names the path and the reason.
    """

    def __init__(self, path: str | os.PathLike[str], fps: float = 30.0, *, crf: int = 23,
                 preset: str = "medium", pad_to_even: bool = True) -> None:
        check_range("VideoWriter", "fps", fps, 0.0, low_open=True)
        check_range("VideoWriter", "crf", crf, 0, 51)
        self.path = Path(path)
        if self.path.is_dir():
            raise IsADirectoryError(f"cannot write video {self.path}: it is a directory")
        if self.path.suffix.lower() not in VIDEO_SUFFIXES:
            raise ValueError(f"VideoWriter.path = {str(self.path)!r} is invalid: its suffix must be one of "
                             f"{VIDEO_SUFFIXES}")
        self.fps = float(fps)
        self._crf, self._preset, self._pad = int(crf), preset, pad_to_even
        self._tmp = _reserve_temporary(self.path)
        self._proc: subprocess.Popen[bytes] | None = None
        self._stderr = None
        self._shape: tuple[int, int] | None = None
        self.n_frames = 0

    @property
    def closed(self) -> bool:
        """True once :meth:`close` or :meth:`abort` ran."""
        return self._tmp is None

    def append(self, frame: np.ndarray) -> None:
        """Encode one frame.

        Args:
            frame: ``(H, W, 3)`` uint8 RGB; every frame must have the first frame's size.
        """
        if self._tmp is None:
            raise RuntimeError(f"VideoWriter for {self.path} is closed")
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be an (H, W, 3) uint8 RGB array, got {frame.shape} {frame.dtype}")
        if self._proc is None:
            self._start(frame.shape[0], frame.shape[1])
        elif frame.shape[:2] != self._shape:
            raise ValueError(f"frame size {frame.shape[:2]} differs from the first frame's {self._shape}")
        try:
            self._proc.stdin.write(np.ascontiguousarray(frame).data)
        except (BrokenPipeError, OSError) as err:
            message = self._ffmpeg_error()
            self.abort()
            raise RuntimeError(f"ffmpeg stopped while writing {self.path}: {message or err}") from err
        self.n_frames += 1

    def _start(self, height: int, width: int) -> None:
        if (height % 2 or width % 2) and not self._pad:
            raise ValueError(f"frame size {height}x{width} is odd; H.264 yuv420p needs even sizes "
                             "(pass pad_to_even=True, or render an even size)")
        self._shape = (height, width)
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{self.fps:.6g}",
               "-i", "pipe:0", "-an", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
               "-c:v", "libx264", "-preset", self._preset, "-crf", str(self._crf), "-pix_fmt", "yuv420p",
               str(self._tmp)]
        # stderr goes to a file: a pipe nobody reads could fill and deadlock ffmpeg.
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 (lives as long as ffmpeg; closed in _release)
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=self._stderr)

    def _ffmpeg_error(self) -> str:
        if self._proc is not None and self._proc.stdin is not None:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
            self._proc.wait()
        if self._stderr is None:
            return ""
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace").strip()

    def close(self) -> Path:
        """Finish encoding and move the video to ``path`` (idempotent).

        Returns:
            The final path.

        Raises:
            RuntimeError: no frame was appended, or ffmpeg failed; ``path`` is not created.
        """
        if self._tmp is None:
            return self.path
        if self._proc is None:
            self.abort()
            raise RuntimeError(f"no frames were appended; {self.path} was not written")
        message = self._ffmpeg_error()
        if self._proc.returncode != 0:
            self.abort()
            raise RuntimeError(f"ffmpeg failed (exit {self._proc.returncode}) writing {self.path}: {message}")
        try:
            os.replace(self._tmp, self.path)
        except OSError:
            self.abort()
            raise
        self._tmp = None
        self._release()
        return self.path

    def abort(self) -> None:
        """Stop ffmpeg and delete the temporary file; ``path`` is left untouched (idempotent)."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
            self._tmp = None
        self._release()

    def _release(self) -> None:
        if self._proc is not None and self._proc.stdin is not None and not self._proc.stdin.closed:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *rest: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def __del__(self) -> None:
        # A writer dropped without close() must not leave ffmpeg running or a temporary file behind.
        if getattr(self, "_tmp", None) is not None:
            self.abort()


def _reserve_temporary(path: Path) -> Path:
    """Create the hidden temporary file beside ``path``, or raise an ``OSError`` that names ``path``."""
    parent = path.parent
    if not parent.exists():
        raise FileNotFoundError(f"cannot write video {path}: directory {parent} does not exist "
                                "(create it first)")
    if not parent.is_dir():
        raise NotADirectoryError(f"cannot write video {path}: {parent} is not a directory")
    # os.open with O_EXCL rather than mkstemp: mkstemp's 0600 mode would survive the rename.
    tmp = parent / f".{path.name}.{secrets.token_hex(4)}.partial{path.suffix}"
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except OSError as err:
        raise type(err)(err.errno, f"cannot write video {path}: {err.strerror} (in {parent})") from err
    return tmp


def read_video(path: str | os.PathLike[str]) -> tuple[np.ndarray, float]:
    """Decode a whole video (for tests and small clips).

    Args:
        path: video file.

    Returns:
        ``frames`` ``(T, H, W, 3)`` uint8 RGB and the frame rate in frames per second.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no video at {path}")
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3) for raw in reader]
    if not frames:
        return np.zeros((0, height, width, 3), dtype=np.uint8), float(meta["fps"])
    return np.stack(frames), float(meta["fps"])


@dataclass(frozen=True)
class FrameClock:
    """Which simulation steps to grab a video frame at, for a steady ``fps`` in simulated time.

    Frame ``j`` shows simulated time ``j / fps`` and is taken after step ``round(j / (fps * sim_dt))``
    (step 0 is the initial state), so a video played at ``fps`` runs in real time. Rendering is then
    called only at those steps, never inside every physics step.
    """

    sim_dt: float
    """Seconds of simulated time per step (the physics step, or the control step if frames are taken
    between control steps)."""
    fps: float = 30.0
    """Video frames per second of simulated time; at most ``1 / sim_dt``."""

    def __post_init__(self) -> None:
        check_range("FrameClock", "sim_dt", self.sim_dt, 0.0, low_open=True)
        check_range("FrameClock", "fps", self.fps, 0.0, 1.0 / self.sim_dt, low_open=True)

    @property
    def steps_per_frame(self) -> float:
        """Mean number of steps between frames (>= 1, usually not an integer)."""
        return 1.0 / (self.fps * self.sim_dt)

    def due(self, step: int) -> bool:
        """True if a frame should be grabbed after ``step`` steps (state at time ``step * sim_dt``)."""
        j = round(step / self.steps_per_frame)
        return step >= 0 and round(j * self.steps_per_frame) == step

    def steps(self, n_steps: int) -> np.ndarray:
        """``(n_frames,)`` int64 steps in ``[0, n_steps]`` at which to grab frames, increasing."""
        n_frames = math.floor(n_steps / self.steps_per_frame + 1e-9) + 1
        steps = np.rint(np.arange(n_frames) * self.steps_per_frame).astype(np.int64)
        return steps[steps <= n_steps]
