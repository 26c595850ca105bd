"""Tests of the TTS module: piper's "joe" voice with its own timing, espeak-ng with alignment.

The pure parts (span → timing conversion, word labelling, text preparation, script assembly) are
tested on hand-made inputs; the engines end to end on short texts, sharing one loaded voice.
"""

from __future__ import annotations

import itertools
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.markup import parse
from talkinghead.speech.engines import EspeakEngine
from talkinghead.speech.phones import SAPI_PHONES
from talkinghead.speech.piper_chunks import read_chunk
from talkinghead.speech.piper_timing import (
    PhonemeSpan,
    TimingRules,
    label_words,
    space_shares,
    spans_to_timing,
)
from talkinghead.speech.sentences import MAX_WORDS, SENTENCE_PAUSE, split_sentences, spoken_text
from talkinghead.speech.sequence_align import align_sequences
from talkinghead.speech.text import normalize_words
from talkinghead.speech.timing import SILENCE, Segment, Timing
from talkinghead.speech.tts import Speech, get_engine, preload, speak, speech_parts, synthesize_script
from talkinghead.speech.utterance import silence

RATE = 22_050


def assert_well_formed(speech: Speech, text_words: list[str]) -> None:
    """Phones cover [0, duration) without gaps, are SAPI, words are ours, in order, inside."""
    timing = speech.timing
    assert timing.duration == pytest.approx(speech.audio.duration, abs=1e-9)
    phones = timing.phones
    assert phones[0].start == 0.0
    assert phones[-1].end == pytest.approx(timing.duration, abs=1e-9)
    for a, b in itertools.pairwise(phones):
        assert a.end == pytest.approx(b.start, abs=1e-9)
        assert not (a.label == SILENCE and b.label == SILENCE), "adjacent silences must be merged"
    assert all(p.end > p.start for p in phones)
    assert {p.label for p in phones} <= set(SAPI_PHONES)
    assert [w.label for w in timing.words] == text_words
    previous_end = 0.0
    for w in timing.words:
        assert previous_end - 1e-9 <= w.start <= w.end <= timing.duration + 1e-9
        previous_end = w.end


# --- pure functions -------------------------------------------------------------------------------


def spans(text: str, samples: int = 100) -> list[PhonemeSpan]:
    """One span of ``samples`` per symbol, framed by piper's ``^`` and ``$``."""
    return [PhonemeSpan(s, samples) for s in ["^", *text, "$"]]


def test_spans_to_timing_assigns_marks_spaces_and_punctuation() -> None:
    rules = TimingRules(space_to_next=0.75)
    timing = spans_to_timing(spans("hˈiː wɛnt."), 1000, ["he", "went"], rules)
    got = [(p.label, round(p.start, 3), round(p.end, 3)) for p in timing.phones]
    # ^ | h | ˈ i ː (stress to the vowel after, length to the vowel before) | space 1/4 back, 3/4 on
    assert got == [
        ("sil", 0.0, 0.1),
        ("h", 0.1, 0.2),
        ("iy", 0.2, 0.525),
        ("w", 0.525, 0.7),
        ("eh", 0.7, 0.8),
        ("n", 0.8, 0.9),
        ("t", 0.9, 1.0),
        ("sil", 1.0, 1.2),  # "." and "$"
    ]
    assert timing.duration == pytest.approx(1.2)
    assert [(w.label, round(w.start, 3), round(w.end, 3)) for w in timing.words] == [
        ("he", 0.1, 0.525),
        ("went", 0.525, 1.0),
    ]


def test_space_after_punctuation_is_silence() -> None:
    timing = spans_to_timing(spans("hˈaɪ, ju"), 1000, ["hi", "you"])
    labels = [p.label for p in timing.phones]
    assert labels == ["sil", "h", "ay", "sil", "y", "uw", "sil"]
    # ", " is one pause of 2 symbols
    assert timing.phones[3].duration == pytest.approx(0.2)


def test_space_rules_share_out() -> None:
    assert space_shares(TimingRules(space_to_next=0.5)) == (0.5, 0.0, 0.5)
    assert space_shares(TimingRules(space_silence=True)) == (0.0, 1.0, 0.0)
    with_sil = spans_to_timing(spans("ɐ bi"), 1000, ["a", "bee"], TimingRules(space_silence=True))
    assert [p.label for p in with_sil.phones] == ["sil", "ah", "sil", "b", "iy", "sil"]
    with pytest.raises(ValueError):
        TimingRules(space_to_next=1.5)


def test_label_words_when_espeak_glues_words() -> None:
    # espeak-ng says "in the house" as two groups: "ɪnðə hˈaʊs"
    timing = spans_to_timing(spans("ɪnðə hˈaʊs"), 1000, ["in", "the", "house"])
    words = [(w.label, round(w.start, 3), round(w.end, 3)) for w in timing.words]
    assert [w[0] for w in words] == ["in", "the", "house"]
    phones = {p.label: p for p in timing.phones}
    assert words[0][1] == pytest.approx(phones["ih"].start)
    assert words[1][1] == pytest.approx(phones["dh"].start)
    assert words[0][2] == words[1][1]
    assert words[2][1] == pytest.approx(phones["h"].start)


def test_label_words_always_one_segment_per_word() -> None:
    groups = [[Segment("k", 0.0, 0.1), Segment("ae", 0.1, 0.2), Segment("t", 0.2, 0.3)]]
    out = label_words(groups, ["cat", "zzz", "dog"])
    assert [w.label for w in out] == ["cat", "zzz", "dog"]
    assert all(a.end <= b.start + 1e-12 for a, b in itertools.pairwise(out))


def test_align_sequences_pairs_equal_phones() -> None:
    assert align_sequences(["k", "ae", "t"], ["k", "t"]) == [0, None, 1]
    assert align_sequences(["k", "ae", "t"], ["k", "ah", "t", "s"]) == [0, 1, 2]
    assert align_sequences([], ["k"]) == []
    assert align_sequences(["k"], []) == [None]


def test_read_chunk_splits_blanks_and_skips_unknown_phonemes() -> None:
    id_map = {"^": [1], "$": [2], "_": [0], "a": [14], "b": [15]}
    chunk = SimpleNamespace(
        audio_float_array=np.zeros(100, np.float32),
        phonemes=["a", "☃", "b"],  # "☃" is not in the id map: piper dropped it
        phoneme_ids=[1, 0, 14, 0, 15, 0, 2],
        phoneme_id_samples=np.array([10, 5, 20, 5, 30, 10, 20]),
        phoneme_alignments=None,
    )
    read = read_chunk(chunk, id_map)
    assert read.symbols == ("^", "a", "b", "$")
    assert read.own == (10, 20, 30, 20)
    assert read.blank == (5, 5, 10, 0)
    to_next = read.spans(TimingRules(blank_to_next=1.0))
    assert to_next is not None
    assert [s.samples for s in to_next] == [10, 25, 35, 30]
    to_previous = read.spans(TimingRules(blank_to_next=0.0))
    assert to_previous is not None
    assert [s.samples for s in to_previous] == [15, 25, 40, 20]


def test_read_chunk_without_durations() -> None:
    chunk = SimpleNamespace(
        audio_float_array=np.zeros(10, np.float32),
        phonemes=["a"],
        phoneme_ids=[1, 0, 14, 0, 2],
        phoneme_id_samples=None,
        phoneme_alignments=None,
    )
    assert read_chunk(chunk, {"^": [1], "$": [2], "_": [0], "a": [14]}).spans() is None


def test_spoken_text_expands_and_keeps_prosodic_punctuation() -> None:
    assert spoken_text("It costs $20.50, really!") == "it costs twenty dollars and fifty cents, really!"
    assert (
        spoken_text("A well-known fact — 3.5% (roughly).")
        == "a well known fact, three point five percent roughly."
    )
    assert spoken_text("Wait... what?!") == "wait. what?"
    for text in ("It costs $20.50, really!", "A well-known fact — 3.5% (roughly)."):
        assert normalize_words(spoken_text(text)) == normalize_words(text)


def test_split_sentences_keeps_every_word() -> None:
    text = 'He said "stop." Then he left!\n\nA new paragraph without a stop\nand its second line'
    parts = split_sentences(text)
    assert parts == [
        'He said "stop."',
        "Then he left!",
        "A new paragraph without a stop\nand its second line",
    ]
    assert [w for p in parts for w in normalize_words(p)] == normalize_words(text)
    long = " ".join(["word"] * 450)
    assert [len(p.split()) for p in split_sentences(long)] == [200, 200, 50]


class FakeEngine:
    """An engine without a model: one 0.1 s tone-free stretch with one ``ah`` per word."""

    name = "fake"
    sample_rate = 1000

    def synthesize(self, text: str) -> Speech:
        words = normalize_words(text)
        n = 100 * len(words)
        phones = tuple(Segment("ah", 0.1 * k, 0.1 * (k + 1)) for k in range(len(words)))
        word_segs = tuple(Segment(w, p.start, p.end) for w, p in zip(words, phones, strict=True))
        audio = silence(n / 1000, 1000, self.name).audio
        return Speech(audio, Timing(n / 1000, word_segs, phones), self.name)


def test_synthesize_script_honours_pauses() -> None:
    script = parse('<break time="200ms"/>one two<break time="500ms"/>three<head_motion_break/>four')
    speech = synthesize_script(script, FakeEngine())
    assert [w.label for w in speech.timing.words] == ["one", "two", "three", "four"]
    sils = [p for p in speech.timing.phones if p.label == SILENCE]
    assert [round(p.duration, 3) for p in sils] == [0.2, 0.5, 0.3]
    assert speech.audio.duration == pytest.approx(0.2 + 0.2 + 0.5 + 0.1 + 0.3 + 0.1)
    assert speech.timing.duration == pytest.approx(speech.audio.duration)


def test_speech_parts_cut_between_sentences_and_add_up_to_the_whole() -> None:
    script = parse(
        "One two three. Four five. Six seven eight nine ten eleven. Twelve.<break time='400ms'/>Thirteen."
    )
    parts = list(speech_parts(script, FakeEngine(), max_words=4))
    words = [[w.label for w in p.timing.words] for p in parts]
    assert words == [["one", "two", "three"], ["four", "five"], ["six", "seven", "eight", "nine", "ten", "eleven"],
                     ["twelve"], ["thirteen"]]  # fmt: skip
    ends = [p.timing.phones[-1] for p in parts]  # a sentence pause inside a chunk, the break at its end
    assert [round(e.duration, 3) for e in ends[:4]] == [SENTENCE_PAUSE] * 3 + [0.4]
    assert all(e.label == SILENCE for e in ends[:4]) and ends[4].label != SILENCE
    whole = synthesize_script(script, FakeEngine())
    assert sum(p.audio.duration for p in parts) == pytest.approx(whole.audio.duration + 3 * SENTENCE_PAUSE)
    assert [w.label for w in whole.timing.words] == [w for ws in words for w in ws]


def test_speech_parts_first_part_is_bounded_alone() -> None:
    script = parse("Good morning. Place the blue box by the window now. Then go. <break time='300ms'/>Bye.")
    words = [[w.label for w in p.timing.words] for p in speech_parts(script, FakeEngine(), None, 3)]
    assert words == [["good", "morning"], ["place", "the", "blue", "box", "by", "the", "window", "now", "then", "go"],
                     ["bye"]]  # fmt: skip
    bounded = [[w.label for w in p.timing.words] for p in speech_parts(script, FakeEngine(), 9, 3)]
    assert bounded == [["good", "morning"], ["place", "the", "blue", "box", "by", "the", "window", "now"],
                       ["then", "go"], ["bye"]]  # fmt: skip


# --- errors ---------------------------------------------------------------------------------------


def test_unknown_voice() -> None:
    with pytest.raises(InputError, match=r"unknown voice 'robot'.*joe, espeak"):
        get_engine("robot")
    with pytest.raises(InputError, match="unknown voice"):
        speak("hello", voice="robot")


def test_unpronounceable_word_is_named() -> None:
    with pytest.raises(InputError, match="zxqvv"):
        speak("Please say zxqvv now.")


def test_empty_text() -> None:
    with pytest.raises(InputError):
        speak("")
    with pytest.raises(InputError):
        speak("<break/> ... ")
    with pytest.raises(InputError, match="no words"):
        get_engine("joe").synthesize(" ... ")


def test_too_many_words() -> None:
    with pytest.raises(InputError, match="sentence by sentence"):
        get_engine("joe").synthesize("la " * (MAX_WORDS + 1))


def test_missing_espeak_binary() -> None:
    engine = EspeakEngine(binary="espeak-ng-not-installed")
    with pytest.raises(InputError, match=r"install Debian's espeak-ng .*--voice joe"):
        engine.synthesize("hello")


# --- engines end to end ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def joe():
    engine = get_engine("joe")
    engine.voice()  # load once for the module
    return engine


def test_preload_loads_the_voice_or_says_what_is_wrong(joe) -> None:
    assert preload("joe").result(timeout=120) is None
    assert joe._voice is not None
    with pytest.raises(InputError, match="unknown voice 'robot'"):
        preload("robot").result(timeout=10)


def test_piper_speech_is_plausible_and_well_timed(joe) -> None:
    text = "In the house of the rising sun, 3 cats sat quietly. Then the dog barked!"
    speech = joe.synthesize(text)
    words = normalize_words(text)
    assert speech.engine == "joe"
    assert speech.audio.rate == joe.sample_rate == RATE
    assert speech.audio.samples.dtype == np.float32
    assert 0.15 * len(words) < speech.audio.duration < 0.8 * len(words)
    assert speech.audio.rms_dbfs() > -40
    assert_well_formed(speech, words)
    spoken = [p for p in speech.timing.phones if p.label != SILENCE]
    assert len(spoken) > 2 * len(words)
    # the sentence pause is there, between "quietly" and "then"
    w = {s.label: s for s in speech.timing.words}
    gap = [
        p
        for p in speech.timing.phones
        if p.label == SILENCE and w["quietly"].end <= p.start < w["then"].start
    ]
    assert gap and gap[0].duration >= 0.2


def test_piper_timing_matches_piper_alignments(joe) -> None:
    """Our per-id reading of a chunk adds up to piper's own per-phoneme alignments."""
    voice = joe.voice()
    chunk = next(iter(voice.synthesize("hello world", include_alignments=True)))
    read = read_chunk(chunk, voice.config.phoneme_id_map)
    lumped = read.spans(TimingRules(blank_to_next=0.0))
    assert lumped is not None
    assert [(s.symbol, s.samples) for s in lumped] == [
        (a.phoneme, a.num_samples) for a in chunk.phoneme_alignments
    ]


def test_break_inserts_silence(joe) -> None:
    speech = speak('Hello there.<break time="500ms"/>How are you?')
    assert_well_formed(speech, ["hello", "there", "how", "are", "you"])
    w = {s.label: s for s in speech.timing.words}
    gaps = [
        p for p in speech.timing.phones if p.label == SILENCE and w["there"].end <= p.start < w["how"].start
    ]
    assert len(gaps) == 1
    assert gaps[0].duration >= 0.5


ESPEAK = shutil.which("espeak-ng")


@pytest.mark.skipif(ESPEAK is None, reason="espeak-ng is not installed (apt-get install espeak-ng)")
def test_espeak_end_to_end() -> None:
    text = "Good morning, the weather is fine today."
    speech = speak(text, voice="espeak")
    assert speech.engine == "espeak"
    assert speech.audio.rate == get_engine("espeak").sample_rate
    assert 0.15 * 7 < speech.audio.duration < 1.0 * 7
    assert_well_formed(speech, normalize_words(text))


def test_phrase_initial_stops_keep_a_closure_a_video_frame_can_show() -> None:
    # piper gives "Paul" after the sentence pause a ~35 ms /p/, its closure left in the pause; anchored
    # at its burst it keeps 80 ms of closure, so frames at 25 fps show the closed lips before the burst
    speech = get_engine("joe").synthesize("Bob bought a big bag. Paul paid.")
    phones = speech.timing.phones
    k = next(i for i in range(1, len(phones)) if phones[i - 1].label == "sil" and phones[i].label == "p")
    assert phones[k].duration >= 0.08
    paul = next(w for w in speech.timing.words if w.label == "paul")
    assert paul.start == pytest.approx(phones[k].start)
    assert speech.timing.phones_at_frames(25).count("p") >= 2
