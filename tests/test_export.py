"""Exporters: Rhubarb mouth cues from visemes, and the MP4 writer's atomicity."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.export.cues import VISEME_SHAPE, cues_json, cues_tsv, mouth_cues
from talkinghead.export.video import write_video
from talkinghead.speech.audio import Audio
from talkinghead.speech.phones import VISEME_PHONES
from talkinghead.speech.timing import Segment, Timing


def test_every_viseme_has_a_rhubarb_shape():
    assert set(VISEME_SHAPE) == set(VISEME_PHONES)
    assert set(VISEME_SHAPE.values()) <= set("ABCDEFGHX")
    assert VISEME_SHAPE[22] == "A" and VISEME_SHAPE[1] == "X" and VISEME_SHAPE[19] == "G"


def test_cues_merge_equal_shapes_and_cover_the_timing():
    t = Timing(
        1.0,
        (),
        (Segment("sil", 0, 0.2), Segment("b", 0.2, 0.3), Segment("m", 0.3, 0.4), Segment("aa", 0.4, 0.7),
         Segment("sil", 0.7, 1.0)),
    )  # fmt: skip
    cues = mouth_cues(t)
    assert [(c.shape, c.start, c.end) for c in cues] == [
        ("X", 0, 0.2),
        ("A", 0.2, 0.4),
        ("D", 0.4, 0.7),
        ("X", 0.7, 1.0),
    ]
    data = json.loads(cues_json(cues, 1.0, "a.wav"))
    assert data["metadata"] == {"soundFile": "a.wav", "duration": 1.0}
    assert [c["value"] for c in data["mouthCues"]] == ["X", "A", "D", "X"]
    assert cues_tsv(cues).splitlines() == ["0.00\tX", "0.20\tA", "0.40\tD", "0.70\tX", "1.00\tX"]


def test_video_writer_leaves_nothing_when_frames_fail(tmp_path):
    def frames():
        yield np.zeros((64, 64, 3), np.uint8)
        raise RuntimeError("renderer broke")

    out = tmp_path / "x.mp4"
    with pytest.raises(RuntimeError):
        write_video(out, frames(), 25, Audio(np.zeros(16000, np.float32), 16000))
    assert list(tmp_path.iterdir()) == []


def test_video_writer_refuses_bad_names_and_empty_input(tmp_path):
    with pytest.raises(InputError, match="mp4"):
        write_video(tmp_path / "x.avi", iter([np.zeros((8, 8, 3), np.uint8)]), 25)
    with pytest.raises(InputError, match="no video frames"):
        write_video(tmp_path / "x.mp4", iter([]), 25)
    assert list(tmp_path.iterdir()) == []


def test_video_has_audio_of_the_same_length(tmp_path):
    import av

    out = tmp_path / "y.mp4"
    n = write_video(
        out,
        (np.full((48, 64, 3), i * 5, np.uint8) for i in range(50)),
        25,
        Audio(np.zeros(32000, np.float32), 16000),
    )
    assert n == 50
    with av.open(str(out)) as c:
        d = {s.type: float(s.duration * s.time_base) for s in c.streams}
    assert abs(d["video"] - 2.0) < 0.05 and abs(d["audio"] - 2.0) < 0.05


def test_webm_is_vp9_and_opus_of_the_same_length(tmp_path):
    import av

    out = tmp_path / "y.webm"
    n = write_video(out, (np.full((48, 64, 3), i * 5, np.uint8) for i in range(50)), 25,
                    Audio(np.zeros(22050 * 2, np.float32), 22050))  # fmt: skip
    assert n == 50
    with av.open(str(out)) as c:
        assert [s.codec_context.name for s in c.streams] == ["vp9", "opus"]
        frames = sum(1 for _ in c.decode(video=0))
    with av.open(str(out)) as c:
        seconds = sum(a.samples for a in c.decode(audio=0)) / c.streams.audio[0].rate
    assert frames == 50 and abs(seconds - 2.0) < 0.04


def test_video_writer_keeps_audio_in_sync_over_many_pieces(tmp_path):
    import av

    from talkinghead.export.video import VideoWriter

    out = tmp_path / "parts.mp4"
    frames = [13, 7, 30, 1, 19]  # parts of odd lengths: each piece of audio lasts exactly its frames
    with VideoWriter(out, 25) as video:
        for k, n in enumerate(frames):
            t = np.arange(round(n / 25 * 16000)) / 16000
            video.add_audio(Audio((0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32), 16000))
            for i in range(n):
                video.add_frame(np.full((48, 64, 3), (k * 40 + i) % 255, np.uint8))
    assert video.frames == sum(frames)
    with av.open(str(out)) as c:
        d = {s.type: float(s.duration * s.time_base) for s in c.streams}
    assert d["video"] == pytest.approx(sum(frames) / 25)
    assert abs(d["audio"] - d["video"]) < 1024 / 44100 + 1e-6  # within one AAC frame


def test_video_writer_drops_the_file_on_error(tmp_path):
    from talkinghead.export.video import VideoWriter

    out = tmp_path / "broken.mp4"
    with pytest.raises(RuntimeError), VideoWriter(out, 25) as video:
        video.add_audio(Audio(np.zeros(8000, np.float32), 16000))
        video.add_frame(np.zeros((48, 64, 3), np.uint8))
        raise RuntimeError("renderer broke")
    assert list(tmp_path.iterdir()) == []


def test_video_writer_encodes_a_reused_buffer_frame_by_frame(tmp_path):
    import av

    from talkinghead.export.video import VideoWriter

    out = tmp_path / "reused.mp4"
    buffer = np.zeros((48, 64, 3), np.uint8)
    levels = [20, 120, 220, 70]
    with VideoWriter(out, 25, audio=False) as video:
        for level in levels:
            buffer[...] = level  # the caller renders into one buffer; the writer encodes later
            video.add_frame(buffer)
    with av.open(str(out)) as c:
        means = [float(f.to_ndarray(format="rgb24").mean()) for f in c.decode(video=0)]
    assert means == pytest.approx(levels, abs=4)


def test_video_writer_raises_the_encoders_error_and_drops_the_file(tmp_path, monkeypatch):
    from talkinghead.export.video import VideoWriter

    real = VideoWriter._encode_frame

    def failing(self, img):  # the encoder thread fails on its third frame (e.g. a full disk)
        if self._encoded == 2:
            raise OSError("No space left on device")
        real(self, img)

    monkeypatch.setattr(VideoWriter, "_encode_frame", failing)
    out = tmp_path / "full.mp4"
    with pytest.raises(OSError, match="No space"), VideoWriter(out, 25, audio=False) as video:
        for _ in range(200):  # raised by a later add_frame, or at the end of the block
            video.add_frame(np.zeros((48, 64, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    with pytest.raises(InputError, match="H×W×3 uint8"), VideoWriter(tmp_path / "bad.mp4", 25) as video:
        video.add_frame(np.zeros((48, 64), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_x264_params_leave_out_avx512_only():
    import av  # noqa: F401 (loads the libx264 whose flags are read)

    from talkinghead.export.video import X264_AVX512, X264_PARAMS, x264_params

    params = x264_params()
    assert params.startswith(X264_PARAMS)
    if ":asm=" in params:  # a CPU with AVX-512: every other instruction set it has stays on
        mask = int(params.rsplit(":asm=", 1)[1])
        assert mask and not mask & X264_AVX512


_ENCODE_ONCE = """
import hashlib, sys
import numpy as np
from talkinghead.export.video import write_video
rng = np.random.default_rng(0)
tex = rng.integers(0, 256, (128, 384, 3), dtype=np.uint8)
frames = []
for i in range(50):  # 32-pixel tiles, each moving on its own: B-frames and MB-tree at work
    f = np.empty((64, 320, 3), np.uint8)
    for y in range(0, 64, 32):
        for x in range(0, 320, 32):
            dy, dx = 16 + int(8 * np.sin(i / 4 + x / 50)), 16 + int(8 * np.cos(i / 5 + y / 40))
            f[y : y + 32, x : x + 32] = tex[y + dy : y + dy + 32, x + dx : x + dx + 32]
    frames.append(f)
write_video(sys.argv[1], frames, 25.0)
print(hashlib.sha256(open(sys.argv[1], "rb").read()).hexdigest())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="MALLOC_PERTURB_ is glibc's")
def test_the_same_frames_make_the_same_file_whatever_the_heap_held(tmp_path):
    """x264's AVX-512 MB-tree code read memory it never wrote, so a 320-pixel-wide video depended on
    what the heap held (the default speaker's frames differed from one run to the next); glibc's
    ``MALLOC_PERTURB_`` fills fresh and freed memory with another byte in each child."""
    digests = set()
    for perturb in ("0", "1", "165"):
        proc = subprocess.run(
            [sys.executable, "-c", _ENCODE_ONCE, str(tmp_path / f"p{perturb}.mp4")],
            capture_output=True, text=True, timeout=120, env={**os.environ, "MALLOC_PERTURB_": perturb},
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        digests.add(proc.stdout.strip())
    assert len(digests) == 1
