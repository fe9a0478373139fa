"""Writing rendered frames as a video: MP4 (H.264) through the ffmpeg binary that the PyPI
package ``imageio-ffmpeg`` ships, or an animated GIF (Pillow) where that package is missing.

    from es_impedance.learn.video import write_video
    path = write_video("out/episode.mp4", frames, fps=50)   # frames: (H, W, 3) uint8 each

``write_video`` returns the path it wrote: ``.mp4`` when ffmpeg is available, otherwise the
same name with ``.gif`` (and a warning saying how to get MP4). A ``.gif`` path always gives a
GIF. The file appears atomically (written under a temporary name, then renamed).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["VIDEO_SUFFIXES", "ffmpeg_available", "label_frames", "write_video"]

VIDEO_SUFFIXES = (".mp4", ".gif")


def ffmpeg_available() -> bool:
    """True when the ``imageio-ffmpeg`` package and its ffmpeg binary are installed."""
    try:
        import imageio_ffmpeg

        return os.path.exists(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError, OSError):
        return False


def check_video_path(path) -> Path:
    """A writable video path ending in .mp4 or .gif (the folder must exist)."""
    p = Path(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise InvalidInputError(f"video: expected a file name ending in {' or '.join(VIDEO_SUFFIXES)}, got {str(path)!r}")
    if not p.parent.is_dir():
        raise InvalidInputError(f"video: the folder {str(p.parent)!r} does not exist")
    return p


def _frames(frames) -> list[np.ndarray]:
    out = [np.asarray(f) for f in frames]
    if not out:
        raise InvalidInputError("frames: expected at least one frame, got none")
    shape = out[0].shape
    for i, f in enumerate(out):
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3 or f.shape != shape:
            raise InvalidInputError(f"frames[{i}]: expected uint8 (H, W, 3) like frame 0 {shape}, got {f.dtype} {f.shape}")
    return out


def write_video(path, frames, fps: float) -> Path:
    """Write ``frames`` (a sequence of (H, W, 3) uint8 arrays of one size) at ``fps`` frames
    per second; returns the path written (see the module docstring)."""
    p = check_video_path(path)
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)) or not 0 < fps <= 240:
        raise InvalidInputError(f"fps: expected a number in (0, 240] frames per second, got {fps!r}")
    frames = _frames(frames)
    if p.suffix.lower() == ".mp4":
        if ffmpeg_available():
            return _write_mp4(p, frames, float(fps))
        warnings.warn(f"video: no ffmpeg (pip install imageio-ffmpeg for MP4); writing a GIF instead of {p.name}",
                      RuntimeWarning, stacklevel=2)
        p = p.with_suffix(".gif")
    return _write_gif(p, frames, float(fps))


def label_frames(frames, text: str) -> list[np.ndarray]:
    """Copies of ``frames`` with ``text`` written in their top-left corner (white on a dark
    box, Pillow's built-in font)."""
    from PIL import Image, ImageDraw

    out = []
    for f in _frames(frames):
        im = Image.fromarray(f)
        draw = ImageDraw.Draw(im)
        box = draw.textbbox((4, 3), text)
        draw.rectangle((box[0] - 2, box[1] - 2, box[2] + 2, box[3] + 2), fill=(20, 20, 20))
        draw.text((4, 3), text, fill=(255, 255, 255))
        out.append(np.asarray(im))
    return out


def _tmp(p: Path) -> Path:
    return p.with_name(f".{p.stem}.{os.getpid()}.tmp{p.suffix}")


def _write_mp4(p: Path, frames: list[np.ndarray], fps: float) -> Path:
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    # H.264 with yuv420p needs even sizes: pad by one pixel where odd
    ph, pw = h + (h % 2), w + (w % 2)
    tmp = _tmp(p)
    writer = imageio_ffmpeg.write_frames(str(tmp), (pw, ph), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=1, quality=7, ffmpeg_log_level="error")
    try:
        writer.send(None)
        for f in frames:
            if (ph, pw) != (h, w):
                f = np.pad(f, ((0, ph - h), (0, pw - w), (0, 0)), mode="edge")
            writer.send(np.ascontiguousarray(f))
        writer.close()
        os.replace(tmp, p)
    except BaseException:
        writer.close()
        if tmp.exists():
            tmp.unlink()
        raise
    return p


def _write_gif(p: Path, frames: list[np.ndarray], fps: float) -> Path:
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    tmp = _tmp(p)
    try:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(int(round(1000.0 / fps)), 20), loop=0)
        os.replace(tmp, p)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    return p
