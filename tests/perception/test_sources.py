"""Frames from image and video files, and microphone errors, without any device."""

from __future__ import annotations

import numpy as np
import pytest

from m2hri_edge.perception.sources import SourceError, VideoSource, load_frames

cv2 = pytest.importorskip("cv2", reason="frame sources need opencv-python-headless<5")


def _wave_video(path, photo: np.ndarray, frames: int = 16) -> None:
    h, w, _ = photo.shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    assert writer.isOpened()
    for t in range(frames):
        f = photo.copy()
        x = 300 + (30 if t % 2 else 0)
        f[40:110, x : x + 35] = (120, 70, 50)
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()


def test_image_file_is_rgb(tmp_path, astronaut):
    p = tmp_path / "a.png"
    cv2.imwrite(str(p), cv2.cvtColor(astronaut, cv2.COLOR_RGB2BGR))
    frame = load_frames(p)
    assert frame.shape == astronaut.shape and np.array_equal(frame, astronaut)


def test_video_file_gives_a_clip_that_shows_the_wave(tmp_path, astronaut, cue_extractor):
    p = tmp_path / "wave.avi"
    _wave_video(p, astronaut)
    clip = load_frames(p, clip_frames=6, stride=1)
    assert clip.shape == (6, *astronaut.shape)
    cues = cue_extractor.cues(clip)
    assert cues.faces == 1 and cues.gesture == "waving"
    with VideoSource(str(p), keep=3) as src:
        n = 0
        while src.read() is not None:
            n += 1
        assert n == 16 and src.clip().shape[0] == 3


def test_bad_sources_name_the_problem(tmp_path):
    with pytest.raises(SourceError, match="no such"):
        load_frames(tmp_path / "none.png")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(SourceError, match="unknown frame file type"):
        load_frames(tmp_path / "x.txt")
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(SourceError, match="not a readable image"):
        load_frames(tmp_path / "broken.png")
    with pytest.raises(SourceError, match="cannot open"):
        VideoSource(str(tmp_path / "missing.avi"))


def test_microphone_failure_is_a_clear_error(capsys):
    from m2hri_edge.cli import main
    from m2hri_edge.perception.microphone import Microphone, MicrophoneError

    with pytest.raises(MicrophoneError, match="no-such-device|sounddevice|PortAudio"):
        next(Microphone("no-such-device").chunks())
    # the listen command reports a bad model or microphone in one line
    assert main(["listen", "--model", "/nonexistent-model"]) == 2
    assert "m2hri listen:" in capsys.readouterr().err
