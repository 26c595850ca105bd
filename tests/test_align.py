"""Forced alignment and phone recognition on real recordings (GRID s1, VidTIMIT fadg0)."""

from __future__ import annotations

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.speech.align import Aligner, AlignSettings, align_audio, align_file, recognize_phones
from talkinghead.speech.audio import Audio, load_audio
from talkinghead.speech.phones import PHONE_VISEME

GRID_UNIT = 1 / 25000


def grid_words(path):
    rows = [line.split() for line in path.read_text().splitlines()]
    return [(w, int(a) * GRID_UNIT, int(b) * GRID_UNIT) for a, b, w in rows if w not in ("sil", "sp")]


def check_covering(timing):
    assert timing.phones[0].start == 0
    assert abs(timing.phones[-1].end - timing.duration) < 1e-6
    for a, b in zip(timing.phones, timing.phones[1:], strict=False):
        assert abs(a.end - b.start) < 1e-6 and a.end > a.start
    assert all(p.label in PHONE_VISEME for p in timing.phones)


def test_grid_clip_aligns_close_to_the_corpus_alignment(grid_dev):
    ref = grid_words(grid_dev / "bbaz4n.align")
    timing = align_file(grid_dev / "bbaz4n.mpg", " ".join(w for w, _, _ in ref))
    assert [w.label for w in timing.words] == [w for w, _, _ in ref]
    err = [abs(s.start - a) for (_, a, _), s in zip(ref, timing.words, strict=True)]
    assert np.mean(err) < 0.05
    check_covering(timing)
    # 'bin' starts with a bilabial closure
    assert timing.phone_labels(spoken_only=True)[:3] == ["b", "ih", "n"]
    frames = timing.phones_at_frames(25)
    assert len(frames) == 75


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("sa1", "She had your dark suit in greasy wash water all year."),
        ("sa2", "Don't ask me to carry an oily rag like that."),
    ],
)
def test_vidtimit_transcribed_sentences_align(vidtimit, name, text):
    timing = align_file(vidtimit / f"{name}.mp4", text)
    assert len(timing.words) == len(text.split())
    assert timing.words[0].start > 0.1  # leading silence is silence
    check_covering(timing)


def test_vidtimit_untranscribed_sentence_gives_phones(vidtimit):
    timing = recognize_phones(load_audio(vidtimit / "si1279.wav"))
    spoken = timing.phone_labels(spoken_only=True)
    assert len(spoken) > 10
    assert timing.words == ()
    check_covering(timing)


def test_out_of_dictionary_word_gets_a_g2p_pronunciation(vidtimit):
    # "greasy" replaced by a made-up word: alignment must still place every word
    timing = align_file(vidtimit / "sa1.mp4", "She had your dark suit in greaxy wash water all year.")
    assert [w.label for w in timing.words][6] == "greaxy"


def test_silent_audio_is_refused():
    with pytest.raises(InputError, match="silent"):
        align_audio(Audio(np.zeros(32000, np.float32), 16000), "hello there")


def test_text_too_long_for_the_audio_is_refused(grid_dev):
    audio = load_audio(grid_dev / "bbaz4n.mpg")
    with pytest.raises(InputError, match="too short"):
        align_audio(audio, " ".join(["extraordinarily complicated sentences"] * 20))


def test_mismatched_transcript_is_refused(grid_dev):
    audio = load_audio(grid_dev / "bbaz4n.mpg")
    with pytest.raises(InputError, match="does not match"):
        align_audio(audio, "the quick brown fox jumps over the lazy dog again and again and again")


def test_aligner_gives_up_at_its_deadline(grid_dev):
    audio = load_audio(grid_dev / "bbaz4n.mpg")
    aligner = Aligner(settings=AlignSettings(time_limit_base=0.0, time_limit_factor=0.0))
    with pytest.raises(InputError, match="gave up"):
        aligner.align(audio, "bin blue at z four now")


def test_unpronounceable_token_is_refused(grid_dev):
    audio = load_audio(grid_dev / "bbaz4n.mpg")
    with pytest.raises(InputError, match="zxqvv"):
        align_audio(audio, "bin blue at zxqvv four now")


def test_alignment_does_not_depend_on_what_was_aligned_before(grid_dev):
    a = load_audio(grid_dev / "bbaz4n.mpg")
    b = load_audio(grid_dev / "bbiz2p.mpg")
    text_b = " ".join(w for w, _, _ in grid_words(grid_dev / "bbiz2p.align"))
    fresh = Aligner().align(b, text_b)
    used = Aligner()
    used.align(a, "bin blue at z four now")
    assert used.align(b, text_b) == fresh
