"""MP4s of evaluation episodes for the tasks that render (gymnasium-backed MuJoCo tasks).

Frames come from the gymnasium env's own ``render()`` (``render_mode="rgb_array"``) and are
written with gymnasium's ``save_video`` (the writer behind ``RecordVideo``), which needs the
``moviepy`` package.

Offscreen MuJoCo rendering needs an OpenGL backend. Without ``MUJOCO_GL`` gymnasium would try
GLFW first, which fails on a machine without a display only once MuJoCo makes its render
context, so :func:`choose_gl_backend` probes, in a separate process, ``egl`` and then ``osmesa``
before any episode is played (or only ``MUJOCO_GL`` when it is set), and says what to install
when none works.

A video is small and cheap on purpose: frames of :data:`VIDEO_SIZE` pixels square, without
shadows or multisampling, and at most :data:`MAX_VIDEO_FPS` frames per second of simulated
time (a task that steps at 125 Hz, as Hopper does, is filmed every 5th step). With a software
renderer (Mesa's llvmpipe, what EGL falls back to without a GPU) gymnasium's default 480 x 480
frame with MuJoCo's 4096 x 4096 shadow map and 4 samples costs about 90 ms of CPU; 256 x 256
without shadows about 15 ms, and without multisampling about 7 ms.
"""

from __future__ import annotations

import importlib.util
import math
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from coxq_torchrl import _compat

__all__ = [
    "GL_BACKENDS",
    "MAX_VIDEO_FPS",
    "VIDEO_SIZE",
    "EpisodeRecorder",
    "RENDERING_FAMILIES",
    "VideoUnavailable",
    "choose_gl_backend",
    "probe_gl",
    "render_kwargs",
]

# Families whose envs are gymnasium envs that accept render_mode="rgb_array".
RENDERING_FAMILIES = ("velocity", "navigation")
# Width and height of a video frame, in pixels.
VIDEO_SIZE = 256
# The most frames per second of simulated time a video keeps.
MAX_VIDEO_FPS = 30
# Offscreen backends tried, in this order, when MUJOCO_GL is not set (Linux), and the package
# that provides each.
GL_BACKENDS = ("egl", "osmesa")
GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}

# Make MuJoCo's render context and render one frame: creating a GL context alone succeeds with
# GLFW on a machine without a display; the render context is where it fails.
_PROBE = """
import sys
try:
    import mujoco
    xml = "<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"
    model = mujoco.MjModel.from_xml_string(xml)
    renderer = mujoco.Renderer(model, 32, 32)
    renderer.update_scene(mujoco.MjData(model))
    renderer.render()
    renderer.close()
except Exception as err:
    sys.stdout.write(f"{type(err).__name__}: {err}".splitlines()[0])
    sys.exit(1)
"""


class VideoUnavailable(RuntimeError):
    """No OpenGL backend can render MuJoCo frames offscreen on this machine."""


def render_kwargs(env_name: str) -> dict[str, Any]:
    """The task keyword arguments that make ``env_name`` render frames for a video.

    Raises:
        ValueError: the task does not render.
        ImportError: ``moviepy`` (the MP4 writer) is not installed.
    """
    from coxq_torchrl.envs import get_task

    family = get_task(env_name).family
    if family not in RENDERING_FAMILIES:
        raise ValueError(
            f"--video: {env_name} ({family} family) does not render; video is available for "
            f"the {' and '.join(RENDERING_FAMILIES)} tasks."
        )
    if importlib.util.find_spec("moviepy") is None:
        raise ImportError("--video writes MP4s with moviepy, which is not installed: "
                          "pip install moviepy")
    return {"render_mode": "rgb_array", "width": VIDEO_SIZE, "height": VIDEO_SIZE}


def probe_gl(backend: str | None, timeout: float = 120.0) -> str | None:
    """Whether MuJoCo renders offscreen with ``MUJOCO_GL=backend``: ``None`` if it does, else
    the reason in one line.

    It runs in a child process: a backend that fails can leave the process's OpenGL state
    unusable (or crash it), and MuJoCo binds its backend when it is first imported.
    ``backend=None`` probes with ``MUJOCO_GL`` unset.
    """
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    if backend is not None:
        env["MUJOCO_GL"] = backend
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"rendering one frame did not finish in {timeout:g} s"
    if proc.returncode == 0:
        return None
    reason = proc.stdout.strip().splitlines()
    if reason:
        return reason[-1]
    return f"the probe process died with exit status {proc.returncode}"


def _install_hint(backend: str) -> str:
    package = GL_PACKAGES.get(backend)
    return f"apt-get install {package}" if package else f"the {backend} OpenGL library"


def choose_gl_backend(environ: dict[str, str] | None = None) -> str | None:
    """The ``MUJOCO_GL`` value to render with, checked by :func:`probe_gl`.

    ``MUJOCO_GL`` set: that backend, if it works (it is what was asked for: no other is
    tried). Unset, on Linux: ``egl``, else ``osmesa``. Elsewhere: MuJoCo's default (``None``).

    Raises:
        VideoUnavailable: no backend works; the message says what to install.
    """
    environ = os.environ if environ is None else environ
    requested = environ.get("MUJOCO_GL")
    if requested:
        reason = probe_gl(requested)
        if reason is not None:
            raise VideoUnavailable(
                f"--video: MUJOCO_GL={requested} cannot render here ({reason}); install it "
                f"({_install_hint(requested)}), or unset MUJOCO_GL to try "
                f"{' and '.join(GL_BACKENDS)}."
            )
        return requested
    if platform.system() != "Linux":
        reason = probe_gl(None)
        if reason is not None:
            raise VideoUnavailable(f"--video: MuJoCo cannot render offscreen here ({reason}).")
        return None
    reasons = {}
    for backend in GL_BACKENDS:
        reasons[backend] = probe_gl(backend)
        if reasons[backend] is None:
            return backend
    tried = "; ".join(f"MUJOCO_GL={b}: {r}" for b, r in reasons.items())
    hints = " or ".join(f"{_install_hint(b)} (MUJOCO_GL={b})" for b in GL_BACKENDS)
    raise VideoUnavailable(
        f"--video: no offscreen OpenGL backend renders here ({tried}); install one: {hints}."
    )


class EpisodeRecorder:
    """Collect the frames of one episode of a TorchRL-wrapped gymnasium env, save an MP4.

    Call :meth:`frame` after every env step: it renders every ``stride``-th step, so that the
    video has at most :data:`MAX_VIDEO_FPS` frames per second (``fps``). Shadows and
    multisampling are turned off before the first frame is rendered.
    """

    def __init__(self, env, video_dir: Path, prefix: str) -> None:
        base = env.base_env
        self._gym = _compat.wrapped_env_if_any(base)
        if self._gym is None or not hasattr(self._gym, "render"):
            raise ValueError(f"--video: {type(base).__name__} has no gymnasium env to render.")
        self.video_dir, self.prefix = Path(video_dir), prefix
        step_fps = self._gym.metadata.get("render_fps", MAX_VIDEO_FPS)
        self.stride = max(1, math.ceil(step_fps / MAX_VIDEO_FPS))
        self.fps = step_fps / self.stride
        model = getattr(self._gym.unwrapped, "model", None)
        if model is not None:
            # The render context reads these when it is made, at the first render: no shadow
            # map (4096 x 4096 by default, the largest cost of a software-rendered frame) and
            # no multisampling (4 samples by default, the next largest).
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
        self.frames: list = []
        self._steps = 0

    def frame(self) -> None:
        if self._steps % self.stride == 0:
            self.frames.append(self._gym.render())
        self._steps += 1

    def save(self, episode: int) -> Path:
        from gymnasium.utils.save_video import save_video

        save_video(self.frames, str(self.video_dir), fps=self.fps,
                   name_prefix=f"{self.prefix}", episode_index=episode,
                   episode_trigger=lambda _: True)
        self.frames, self._steps = [], 0
        return self.video_dir / f"{self.prefix}-episode-{episode}.mp4"
