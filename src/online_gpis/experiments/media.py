"""Episode videos from per-step images (imageio with its ffmpeg plugin)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 10) -> Path:
    """Write RGB frames (H, W, 3) uint8, all the same size, as an H.264 MP4; returns the path."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("write_video: no frames")
    shape = frames[0].shape
    if any(f.shape != shape for f in frames) or len(shape) != 3 or shape[2] != 3:
        raise ValueError(f"write_video: frames must all be (H, W, 3), first is {shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=8) as w:
        for f in frames:
            w.append_data(np.asarray(f, dtype=np.uint8))
    return path
