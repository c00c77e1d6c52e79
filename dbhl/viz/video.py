"""mp4 output through imageio's ffmpeg plugin (imageio-ffmpeg ships its own ffmpeg binary)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dbhl.errors import DbhlError

INSTALL_HINT = "pip install imageio==2.38.1 imageio-ffmpeg==0.8.1 (dbhl's own dependencies)"


def check_video_path(path: str) -> Path:
    out = Path(path)
    if out.suffix.lower() != ".mp4":
        raise DbhlError(f"--video {path!r} must end in .mp4")
    return out


def check_video_support() -> None:
    """A one-line DbhlError if imageio or its ffmpeg plugin is missing."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError as err:
        raise DbhlError(f"--video needs {err.name}: {INSTALL_HINT}") from None


class VideoWriter:
    """H.264 mp4 of RGB frames (H, W, 3) uint8; width and height must be even."""

    def __init__(self, path: Path, fps: float) -> None:
        check_video_support()
        import imageio.v2 as iio

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.frames = path, 0
        # macro_block_size=1: keep the size as rendered (libx264 only needs even sizes)
        self._writer = iio.get_writer(str(path), format="FFMPEG", mode="I", fps=fps,
                                      codec="libx264", pixelformat="yuv420p", quality=7,
                                      macro_block_size=1, ffmpeg_log_level="error")

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(frame)
        self.frames += 1

    def close(self) -> None:
        self._writer.close()
