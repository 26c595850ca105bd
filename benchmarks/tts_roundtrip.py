"""Piper's own timing against forced alignment of piper's audio, and the speed of both.

Twenty fixed English sentences (two with made-up names outside the CMU dictionary) are spoken by
piper's "joe" voice; the timing piper gives (``talkinghead.speech.piper_timing``) is compared with what
pocketsphinx finds in the same audio (``align_audio``). Prints ONE JSON object to stdout, progress
to stderr:

* ``phone_agreement`` / ``viseme_agreement``: 1 − Levenshtein distance / aligner length between
  the two spoken phone sequences (silences removed), mean over sentences; the visemes variant
  first maps both sides to Table 2.1's 22 visemes.
* ``phone_start_error_ms_*``: |start difference| of phones the edit alignment pairs with the same
  label; ``word_boundary_error_ms_*``: |difference| of word starts and ends (words pair by index,
  both sides carry the same normalised words). ``*_bias_ms`` is the mean signed difference
  (piper − aligner): positive means piper's boundaries come later than the aligner's.
* ``tts_rtf`` / ``align_rtf``: synthesis / alignment wall time over audio duration, one-off
  loading excluded and reported as ``*_load_s``.
* ``timing_rules``: the boundary errors for a grid of ``piper_timing.TimingRules`` (how piper's blank ids
  and word-joining spaces are shared out) on the same audio; the rules only change the timing
  conversion, so no resynthesis is needed. ``best_rules`` is the one with the lowest sum of mean
  phone-start and word-boundary error; the top-level errors are for ``piper_timing.DEFAULT_RULES``.

    PYTHONPATH=src .venv/bin/python benchmarks/tts_roundtrip.py
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence

import numpy as np

from talkinghead.speech.align import align_audio
from talkinghead.speech.engines import PiperEngine
from talkinghead.speech.lexicon import Lexicon
from talkinghead.speech.phones import viseme
from talkinghead.speech.piper_chunks import assemble
from talkinghead.speech.piper_timing import DEFAULT_RULES, TimingRules
from talkinghead.speech.text import normalize_words
from talkinghead.speech.timing import SILENCE, Segment, Timing

SENTENCES = (
    "The quick brown fox jumps over the lazy dog.",
    "She sells seashells by the seashore every summer.",
    "Would you like a cup of hot chocolate with your breakfast?",
    "Thirty thousand people watched the final match on Thursday.",
    "My brother bought a beautiful violin from an old shop in Vienna.",
    "Please measure the distance between the two yellow markers.",
    "Joyful children played in the garden until the sun went down.",
    "The judge asked the witness to tell the whole truth.",
    "We visited the zoo and saw a giraffe, a zebra and three huge penguins.",
    "Professor Blorfington explained the strange results to the committee.",
    "How much wood would a woodchuck chuck if it could chuck wood?",
    "Our neighbor fixed the broken fence with nails and a heavy hammer.",
    "Engineers are testing a new battery that charges in minutes.",
    "The orchestra rehearsed the symphony for nearly four hours.",
    "Quizzleworth and Mavrodine met at the station at noon.",
    "Reading poetry aloud helps you notice the rhythm of language.",
    "Thank you for waiting, the doctor will see you shortly.",
    "A thin layer of ice covered the pond this morning.",
    "They usually go fishing on the lake when the weather is calm.",
    "Choose your words carefully, because measure and pleasure both rhyme with treasure.",
)
WARMUP = "This sentence only warms the models up."
RULE_GRID = tuple(
    [TimingRules(blank, space) for blank in (0.0, 0.5, 1.0) for space in (0.0, 0.5, 0.75, 1.0)]
    + [TimingRules(blank, 0.0, space_silence=True) for blank in (0.0, 0.5, 1.0)]
)


def rule_name(rules: TimingRules) -> str:
    space = "silence" if rules.space_silence else f"{rules.space_to_next:g}"
    return f"blank_to_next={rules.blank_to_next:g} space_to_next={space}"


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def edit_pairs(a: Sequence[object], b: Sequence[object]) -> tuple[int, list[tuple[int, int]]]:
    """Unit-cost Levenshtein distance of ``a`` and ``b`` and the index pairs it matches (equal items)."""
    n, m = len(a), len(b)
    d = np.zeros((n + 1, m + 1), dtype=np.int64)
    d[:, 0] = np.arange(n + 1)
    d[0, :] = np.arange(m + 1)
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            d[i, j] = min(d[i - 1, j] + 1, d[i, j - 1] + 1, d[i - 1, j - 1] + (a[i - 1] != b[j - 1]))
    pairs: list[tuple[int, int]] = []
    i, j = n, m
    while i > 0 and j > 0:
        if d[i, j] == d[i - 1, j - 1] + (a[i - 1] != b[j - 1]):
            if a[i - 1] == b[j - 1]:
                pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif d[i, j] == d[i - 1, j] + 1:
            i -= 1
        else:
            j -= 1
    return int(d[n, m]), pairs[::-1]


def spoken(timing: Timing) -> list[Segment]:
    return [p for p in timing.phones if p.label != SILENCE]


def agreement(a: Sequence[object], ref: Sequence[object]) -> float:
    distance, _ = edit_pairs(a, ref)
    return 1.0 - distance / max(1, len(ref))


def boundary_errors(piper: Timing, ref: Timing) -> tuple[list[float], list[float]]:
    """Signed phone-start and word-boundary differences (piper − aligner) in ms."""
    hyp_phones, ref_phones = spoken(piper), spoken(ref)
    _, pairs = edit_pairs([p.label for p in hyp_phones], [p.label for p in ref_phones])
    phone_err = [(hyp_phones[i].start - ref_phones[j].start) * 1000 for i, j in pairs]
    word_err: list[float] = []
    for hw, rw in zip(piper.words, ref.words, strict=False):
        word_err += [(hw.start - rw.start) * 1000, (hw.end - rw.end) * 1000]
    return phone_err, word_err


def stats(signed: Sequence[float]) -> tuple[float, float, float]:
    """Mean and p95 of the absolute differences, and the mean signed difference (bias)."""
    if not signed:
        return float("nan"), float("nan"), float("nan")
    values = np.abs(np.asarray(signed))
    return float(np.mean(values)), float(np.percentile(values, 95)), float(np.mean(signed))


def main() -> None:
    lexicon = Lexicon.default()
    oov = sorted({w for s in SENTENCES for w in normalize_words(s) if w not in lexicon})
    engine = PiperEngine()

    t0 = time.perf_counter()
    engine.voice()
    tts_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    warm = assemble(engine.render(WARMUP), engine.sample_rate, engine.name)
    tts_warmup = time.perf_counter() - t0
    t0 = time.perf_counter()
    align_audio(warm.audio, WARMUP)
    align_load = time.perf_counter() - t0
    log(f"loaded piper in {tts_load:.2f} s (+{tts_warmup:.2f} s warm-up), aligner in {align_load:.2f} s")

    tts_time = align_time = audio_time = 0.0
    phone_agree: list[float] = []
    viseme_agree: list[float] = []
    grid = RULE_GRID if DEFAULT_RULES in RULE_GRID else (*RULE_GRID, DEFAULT_RULES)
    errors: dict[TimingRules, tuple[list[float], list[float]]] = {rules: ([], []) for rules in grid}
    mismatched_words: list[str] = []
    for k, text in enumerate(SENTENCES, start=1):
        t0 = time.perf_counter()
        rendered = engine.render(text)
        speech = assemble(rendered, engine.sample_rate, engine.name, DEFAULT_RULES)
        tts_time += time.perf_counter() - t0
        audio_time += speech.audio.duration

        t0 = time.perf_counter()
        ref = align_audio(speech.audio, text)
        align_time += time.perf_counter() - t0

        if [w.label for w in speech.timing.words] != normalize_words(text):
            mismatched_words.append(text)
        hyp_labels = [p.label for p in spoken(speech.timing)]
        ref_labels = [p.label for p in spoken(ref)]
        phone_agree.append(agreement(hyp_labels, ref_labels))
        viseme_agree.append(agreement([viseme(p) for p in hyp_labels], [viseme(p) for p in ref_labels]))
        for rules in grid:
            timing = assemble(rendered, engine.sample_rate, engine.name, rules).timing
            phone_err, word_err = boundary_errors(timing, ref)
            errors[rules][0].extend(phone_err)
            errors[rules][1].extend(word_err)
        log(f"[{k:2d}/{len(SENTENCES)}] {speech.audio.duration:5.2f} s  phones {phone_agree[-1]:.2f}  {text}")

    table: dict[str, dict[str, float]] = {}
    for rules, (phone_err, word_err) in errors.items():
        pm, pp, pb = stats(phone_err)
        wm, wp, wb = stats(word_err)
        table[rule_name(rules)] = {
            "phone_start_error_ms_mean": round(pm, 1),
            "phone_start_error_ms_p95": round(pp, 1),
            "phone_start_bias_ms": round(pb, 1),
            "word_boundary_error_ms_mean": round(wm, 1),
            "word_boundary_error_ms_p95": round(wp, 1),
            "word_boundary_bias_ms": round(wb, 1),
        }
    best = min(
        table, key=lambda r: table[r]["phone_start_error_ms_mean"] + table[r]["word_boundary_error_ms_mean"]
    )
    chosen = table[rule_name(DEFAULT_RULES)]
    result = {
        "sentences": len(SENTENCES),
        "audio_s": round(audio_time, 2),
        "phone_agreement": round(float(np.mean(phone_agree)), 3),
        "viseme_agreement": round(float(np.mean(viseme_agree)), 3),
        "rules": rule_name(DEFAULT_RULES),
        **chosen,
        "phone_pairs": len(errors[DEFAULT_RULES][0]),
        "word_boundaries": len(errors[DEFAULT_RULES][1]),
        "tts_rtf": round(tts_time / audio_time, 4),
        "align_rtf": round(align_time / audio_time, 4),
        "tts_load_s": round(tts_load, 2),
        "tts_warmup_s": round(tts_warmup, 2),
        "align_load_s": round(align_load, 2),
        "oov_words": oov,
        "word_label_mismatches": mismatched_words,
        "timing_rules": table,
        "best_rules": best,
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
