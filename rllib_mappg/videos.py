"""Episode videos: the file names ``rllib evaluate --video`` accepts, headless
MuJoCo rendering, and writing frames as .gif or .mp4."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from rllib_mappg.cli_common import importable


VIDEO_SUFFIXES = {".gif": ("PIL", "pillow"), ".mp4": ("imageio_ffmpeg", "imageio-ffmpeg")}


def check_video_path(video: Any) -> Path:
    """The absolute path of a .gif or .mp4 to write, or ValueError saying what to change."""
    path = Path(os.path.abspath(os.path.expanduser(str(video))))
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"video {path}: give a .gif or .mp4 file name, got {path.suffix or 'none'!r}.")
    if not path.parent.is_dir():
        raise ValueError(f"video {path}: the directory {path.parent} does not exist.")
    module, dist = VIDEO_SUFFIXES[path.suffix.lower()]
    if not importable(module):
        raise ValueError(f"Writing {path.suffix} videos needs {dist}: "
                         "pip install 'rllib-mappg[video]'"
                         + (", or write a .gif." if path.suffix.lower() == ".mp4" else "."))
    return path


def headless_mujoco_gl(env: Any) -> None:
    """Picks MuJoCo's offscreen GL backend where there is no display."""
    # MuJoCo's default GL backend (glfw) needs a display; its offscreen EGL backend
    # runs headless (software Mesa included). Only where the user chose nothing.
    if env == "mamujoco" and not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def render_fps(env: Any) -> float:
    """The env's own frame rate (its ``render_fps`` metadata), else 10."""
    for holder in (env, getattr(env, "par_env", None), getattr(getattr(env, "par_env", None), "unwrapped", None)):
        fps = (getattr(holder, "metadata", None) or {}).get("render_fps")
        if fps:
            return float(fps)
    return 10.0


def write_video(frames: list, path: Path, fps: float) -> None:
    """Writes uint8 RGB ``frames`` to ``path`` (.gif: looping, via pillow; .mp4: H.264
    via imageio-ffmpeg), through a temporary file so that a failed write leaves
    nothing half-written."""
    import imageio.v3 as iio

    if not frames:
        raise ValueError("No frames to write: the env's render() returned nothing.")
    if any(f is None for f in frames):
        raise ValueError("The env's render() returned None: it was not built with "
                         "render_mode='rgb_array' (an env that cannot render?).")
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        if path.suffix.lower() == ".gif":
            iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            iio.imwrite(tmp, np.stack(frames), extension=".mp4", fps=fps, plugin="FFMPEG")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
