"""Forced alignment and phone recognition on real recordings (GRID s1, VidTIMIT fadg0)."""

from __future__ import annotations

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.speech.align import Aligner, AlignSettings, align_audio, align_file, recognize_phones
from talkinghead.speech.audio import Audio, load_audio
from talkinghead.speech.edges import burst_time, refine_edges
from talkinghead.speech.lexicon import Lexicon
from talkinghead.speech.phones import PHONE_VISEME
from talkinghead.speech.timing import Segment, Timing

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
    audio = load_audio(vidtimit / "si1279.wav")
    timing = recognize_phones(audio)
    spoken = timing.phone_labels(spoken_only=True)
    assert len(spoken) > 10
    assert timing.words == ()
    check_covering(timing)
    # the same audio gives the same phones, whatever was recognised before
    recognize_phones(load_audio(vidtimit / "sa1.wav"))
    assert recognize_phones(audio) == timing


def test_recognised_phones_follow_the_transcript_alignment(grid_dev):
    # Without a transcript, the phones of GRID clips agree with the true transcript's alignment on
    # most frames, and the bilabial closures are found (with the priming passes; without them 31 % of
    # the p/b/m frames were found, agreement 0.63).
    agree, found, total = [], 0, 0
    for name in ("bbaz4n", "bbiz2p", "bgbb2p", "bgwb4n"):
        audio = load_audio(grid_dev / f"{name}.mpg")
        n = round(audio.duration * 25)
        text = " ".join(w for w, _, _ in grid_words(grid_dev / f"{name}.align"))
        ref = np.asarray(align_audio(audio, text).phones_at_frames(25, n))
        hyp = np.asarray(recognize_phones(audio).phones_at_frames(25, n))
        agree.append(np.mean([PHONE_VISEME[a] == PHONE_VISEME[b] for a, b in zip(ref, hyp, strict=True)]))
        bil = np.isin(ref, ("p", "b", "m"))
        found += int(np.isin(hyp[bil], ("p", "b", "m")).sum())
        total += int(bil.sum())
    assert np.mean(agree) > 0.70
    assert found / total > 0.4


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


def test_british_letter_name_zed_is_aligned_as_spoken(grid_dev):
    # GRID s1 is British: the letter "z" is "zed"; the dictionary's "zee" alone gave it two phones of three
    timing = align_file(grid_dev / "bbaz4n.mpg", "bin blue at z four now")
    z = next(w for w in timing.words if w.label == "z")
    inside = [p.label for p in timing.phones if p.start >= z.start - 1e-6 and p.end <= z.end + 1e-6]
    assert inside == ["z", "eh", "d"]
    assert Lexicon.default().pronounce("z").phones == ("Z", "IY")  # text to speech keeps the first


def _burst_audio(burst_at: float, rate: int = 16000) -> Audio:
    """0.6 s of faint noise with loud noise from ``burst_at`` on (a release burst and what follows)."""
    rng = np.random.default_rng(0)
    x = 1e-4 * rng.standard_normal(round(0.6 * rate))
    x[round(burst_at * rate) :] += 0.3 * rng.standard_normal(len(x) - round(burst_at * rate))
    return Audio(x.astype(np.float32), rate)


@pytest.mark.parametrize(("stop_start", "expected"), [(0.30, 0.22), (0.10, 0.20)])
def test_phrase_initial_stop_keeps_its_closure_before_the_burst(stop_start, expected):
    # too short (the pause absorbed the silent closure) or too long: 80 ms of closure before the burst.
    # Activity frames are stamped at their 25 ms window's start, like the aligner's: the window from
    # 0.28 s already hears the burst at 0.30 s; inside a stop starting at 0.30 s, the burst is its start.
    audio = _burst_audio(0.30)
    timing = Timing(
        0.6,
        (Segment("pa", stop_start, 0.5),),
        (Segment("sil", 0.0, stop_start), Segment("p", stop_start, 0.36), Segment("aa", 0.36, 0.5),
         Segment("sil", 0.5, 0.6)),
    )  # fmt: skip
    out = refine_edges(timing, audio)
    p = next(s for s in out.phones if s.label == "p")
    assert p.start == pytest.approx(expected) and p.end == pytest.approx(0.36)
    assert out.words[0].start == pytest.approx(expected)
    assert out.phones[0] == Segment("sil", 0.0, p.start)


def test_burst_time_is_the_start_of_the_activity_that_ends_the_stop():
    active = np.zeros(60, bool)
    active[30:] = True
    assert burst_time(active, Segment("b", 0.2, 0.4)) == pytest.approx(0.30)
    assert burst_time(active, Segment("b", 0.32, 0.4)) == pytest.approx(0.32)  # active throughout
    assert burst_time(np.zeros(60, bool), Segment("b", 0.2, 0.4)) == pytest.approx(0.4)  # no burst heard
