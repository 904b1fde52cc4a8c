"""Episode videos (imageio + ffmpeg)."""

import numpy as np
import pytest

from online_gpis.experiments.media import write_video


def test_write_video_and_its_errors(tmp_path):
    frames = [np.full((48, 64, 3), 40 * i, dtype=np.uint8) for i in range(4)]
    path = write_video(tmp_path / "media" / "episode.mp4", frames)
    assert path.is_file() and path.stat().st_size > 0
    import imageio_ffmpeg

    assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] == 4
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "x.mp4", [])
    with pytest.raises(ValueError, match="all be"):
        write_video(tmp_path / "y.mp4", [frames[0], frames[0][:10]])
