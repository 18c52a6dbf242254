"""MP4s of evaluation episodes for the tasks that render (gymnasium-backed MuJoCo tasks).

Frames come from the gymnasium env's own ``render()`` (``render_mode="rgb_array"``) and are
written with gymnasium's ``save_video`` (the writer behind ``RecordVideo``), which needs the
``moviepy`` package. Offscreen MuJoCo rendering needs a GL backend (``MUJOCO_GL=egl`` or
``osmesa`` on a machine without a display).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

__all__ = ["EpisodeRecorder", "RENDERING_FAMILIES", "render_kwargs"]

# Families whose envs are gymnasium envs that accept render_mode="rgb_array".
RENDERING_FAMILIES = ("velocity", "navigation")


def render_kwargs(env_name: str) -> dict[str, Any]:
    """The task keyword arguments that make ``env_name`` render frames.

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
    return {"render_mode": "rgb_array"}


class EpisodeRecorder:
    """Collect the frames of one episode of a TorchRL-wrapped gymnasium env, save an MP4."""

    def __init__(self, env, video_dir: Path, prefix: str) -> None:
        base = env.base_env
        self._gym = getattr(base, "_env", None)
        if self._gym is None or not hasattr(self._gym, "render"):
            raise ValueError(f"--video: {type(base).__name__} has no gymnasium env to render.")
        self.video_dir, self.prefix = Path(video_dir), prefix
        self.fps = self._gym.metadata.get("render_fps", 30)
        self.frames: list = []

    def frame(self) -> None:
        self.frames.append(self._gym.render())

    def save(self, episode: int) -> Path:
        from gymnasium.utils.save_video import save_video

        save_video(self.frames, str(self.video_dir), fps=self.fps,
                   name_prefix=f"{self.prefix}", episode_index=episode,
                   episode_trigger=lambda _: True)
        self.frames = []
        return self.video_dir / f"{self.prefix}-episode-{episode}.mp4"
