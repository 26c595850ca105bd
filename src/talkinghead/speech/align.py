"""Forced alignment and phone recognition with pocketsphinx 5.

Alignment is two passes over the same audio (pocketsphinx' own recipe): ``set_align_text`` and a
decode give the word segmentation; ``set_alignment`` and a second decode give words → phones →
states (10 ms frames). Without a transcript, the bundled phone language model recognises a phone
sequence instead. The result is always a :class:`~talkinghead.speech.timing.Timing` in SAPI phones.

Every decode runs in blocks against a deadline proportional to the audio's duration, so a bad
input can make the aligner fail but never hang.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.audio import ALIGN_RATE, Audio, load_audio, resample
from talkinghead.speech.edges import EdgeSettings, refine_edges
from talkinghead.speech.lexicon import Lexicon
from talkinghead.speech.phones import arpabet_to_sapi
from talkinghead.speech.text import normalize_words
from talkinghead.speech.timing import SILENCE, Segment, Timing

FRAME = 0.01
"""pocketsphinx frame period (s)."""

MIN_PHONE_SECONDS = 0.03
"""Shortest phone the acoustic model can hold: three HMM states of one 10 ms frame each."""

SILENT_DBFS = -50.0
"""Audio whose loudest 25 ms window stays below this level holds no speech."""

PHONE_PRIMING_PASSES = 4
"""Decodes of phone recognition that only adapt the live cepstral means to the recording before the
one that counts, each recognition with a new decoder (:meth:`Aligner._recogniser`): every pass more
(up to this many) brings the recognised visemes and p/b/m closures nearer the transcript's
alignment. One decode of the whole utterance (utterance-level means) does as well on GRID but
labels less of short recordings as speech, and it cannot keep a deadline. Chosen with
``benchmarks/recognize.py``; figures in benchmarks/RESULTS.md."""

CMN_PRIMING_PASSES = 2
"""Decodes of the word pass that only adapt the live cepstral means to the recording: the word
boundaries improve up to two passes, not beyond. Chosen with ``benchmarks/align_grid.py``; figures in
benchmarks/RESULTS.md."""

_BLOCK = ALIGN_RATE // 2  # samples per decode block (0.5 s)
_SKIP = {"<s>", "</s>", "(NULL)", "<sil>", "[NOISE]", "++NOISE++"}


@dataclass(frozen=True)
class AlignSettings:
    """How the aligner works.

    A decode pass has a deadline of ``time_limit_base + time_limit_factor × duration`` seconds of
    wall time. ``edges`` refines word edges next to silence (:mod:`talkinghead.speech.edges`);
    ``None`` keeps pocketsphinx' raw boundaries.
    """

    time_limit_base: float = 10.0
    time_limit_factor: float = 2.0
    edges: EdgeSettings | None = field(default_factory=EdgeSettings)

    def deadline(self, duration: float) -> float:
        return self.time_limit_base + self.time_limit_factor * duration


class Aligner:
    """One pocketsphinx decoder set up for alignment (made lazily); phone recognition makes its own
    per utterance.

    Not thread-safe: use one instance per thread (:func:`default_aligner` does).
    """

    def __init__(self, lexicon: Lexicon | None = None, settings: AlignSettings | None = None):
        self.lexicon = lexicon or Lexicon.default()
        self.settings = settings or AlignSettings()
        self._align_decoder = None
        self._cmn_init = ""
        self._added: set[str] = set()

    # -- decoders -----------------------------------------------------------------------------

    def _aligner(self):
        if self._align_decoder is None:
            # heavy: pocketsphinx loads its models only for alignment or recognition
            from pocketsphinx import Decoder

            # bestpath=False: pocketsphinx' alignment test needs it for long utterances.
            self._align_decoder = Decoder(lm=None, bestpath=False, loglevel="FATAL")
            self._cmn_init = self._align_decoder.get_cmn()
            for name, phones in self.lexicon.alternates():  # the aligner picks the variant spoken
                self._align_decoder.add_word(name, phones, True)
        return self._align_decoder

    @staticmethod
    def _recogniser():
        """A new phone-loop decoder (~0.1 s to make). One per utterance: pocketsphinx carries state
        from one utterance to the next that resetting the cepstral means does not clear (the same
        clip gives different phones after itself or after another clip), so a reused decoder would
        make the phones depend on what was recognised before."""
        # heavy: pocketsphinx loads its models only for alignment or recognition
        from pocketsphinx import Decoder, get_model_path

        return Decoder(
            allphone=os.path.join(get_model_path(), "en-us", "en-us-phone.lm.bin"),
            lm=None,
            lw=2.0,
            pip=0.3,
            beam=1e-200,
            pbeam=1e-20,
            loglevel="FATAL",
        )

    def _decode(self, decoder, pcm: bytes, duration: float, what: str) -> None:
        limit = self.settings.deadline(duration)
        t0 = time.monotonic()
        decoder.start_utt()
        step = 2 * _BLOCK
        for i in range(0, len(pcm), step):
            decoder.process_raw(pcm[i : i + step], no_search=False, full_utt=False)
            if time.monotonic() - t0 > limit:
                decoder.end_utt()
                raise InputError(
                    f"{what}: gave up after {limit:.0f} s for {duration:.1f} s of audio; "
                    "the audio is probably not speech matching the transcript"
                )
        decoder.end_utt()

    # -- public -------------------------------------------------------------------------------

    def align(self, audio: Audio, transcript: str, name: str = "audio") -> Timing:
        """Word and phone timing of ``transcript`` spoken in ``audio``.

        Raises :class:`InputError` for empty or unpronounceable text, silent audio, text too long
        for the audio, or a transcript the decoder cannot fit to the audio.
        """
        words = normalize_words(transcript)
        if not words:
            raise InputError(f"{name}: the transcript is empty; give the words that are spoken")
        audio16 = _prepare(audio, name)
        prons = [self.lexicon.pronounce(w) for w in words]
        n_phones = sum(len(p.phones) for p in prons)
        if n_phones * MIN_PHONE_SECONDS > audio16.duration:
            raise InputError(
                f"{name}: the transcript has {len(words)} words ({n_phones} phones) but the audio is only "
                f"{audio16.duration:.2f} s long, too short to say them; check that text and audio belong together"
            )
        decoder = self._aligner()
        for p in prons:
            if p.source != "cmudict" and p.word not in self._added:
                decoder.add_word(p.word, " ".join(p.phones), True)
                self._added.add(p.word)
        pcm = audio16.to_int16().tobytes()
        # Live cepstral mean normalisation carries over between utterances. So that a result never
        # depends on what was aligned before, every utterance starts from the model's initial
        # means, and priming passes adapt them to this recording before the real ones.
        decoder.set_align_text(" ".join(words))
        decoder.set_cmn(self._cmn_init)
        for _ in range(CMN_PRIMING_PASSES + 1):
            self._decode(decoder, pcm, audio16.duration, f"{name}: alignment")
        if decoder.hyp() is None:
            raise InputError(
                f"{name}: the transcript does not match the audio (no alignment found); "
                "check that the text is what is spoken"
            )
        decoder.set_alignment()
        self._decode(decoder, pcm, audio16.duration, f"{name}: phone alignment")
        alignment = decoder.get_alignment()
        if alignment is None:
            raise InputError(f"{name}: the phone alignment failed; check that the text is what is spoken")
        word_segs: list[Segment] = []
        phone_segs: list[Segment] = []
        spoken = iter(words)
        for entry in alignment:
            start, end = _seconds(entry.start, entry.duration)
            if entry.name in _SKIP or entry.name.startswith("<"):
                phone_segs.append(Segment(SILENCE, start, end))
                continue
            label = next(spoken, entry.name)
            word_segs.append(Segment(label, start, end))
            for ph in entry:
                phone_segs.append(Segment(arpabet_to_sapi(ph.name), *_seconds(ph.start, ph.duration)))
        timing = Timing(audio16.duration, tuple(word_segs), _cover(phone_segs, audio16.duration))
        if self.settings.edges is not None:
            timing = refine_edges(timing, audio16, self.settings.edges)
        return timing

    def recognize(self, audio: Audio, name: str = "audio") -> Timing:
        """Phone sequence and timing of speech without a transcript (no words)."""
        audio16 = _prepare(audio, name)
        decoder = self._recogniser()
        pcm = audio16.to_int16().tobytes()
        for _ in range(PHONE_PRIMING_PASSES + 1):
            self._decode(decoder, pcm, audio16.duration, f"{name}: phone recognition")
        segs = [
            Segment(
                arpabet_to_sapi(s.word) if s.word.upper().rstrip("012") != "SIL" else SILENCE,
                *_seconds(s.start_frame, s.end_frame + 1 - s.start_frame),
            )
            for s in decoder.seg() or []
            if not s.word.startswith("+") and s.word not in ("(NULL)",)
        ]
        if not any(s.label != SILENCE for s in segs):
            raise InputError(f"{name}: no speech was recognised in the audio")
        return Timing(audio16.duration, (), _cover(segs, audio16.duration))


def _seconds(start_frame: int, n_frames: int) -> tuple[float, float]:
    """Start and end (s) of ``n_frames`` 10 ms frames from ``start_frame``, free of float noise."""
    return round(start_frame * FRAME, 3), round((start_frame + n_frames) * FRAME, 3)


def _prepare(audio: Audio, name: str) -> Audio:
    """Resample to 16 kHz and refuse silence."""
    if audio.duration < 0.1:
        raise InputError(
            f"{name}: the audio is only {audio.duration * 1000:.0f} ms long; give recorded speech"
        )
    audio16 = resample(audio, ALIGN_RATE)
    win = int(0.025 * ALIGN_RATE)
    n = len(audio16.samples) // win
    frames = audio16.samples[: n * win].astype(np.float64).reshape(n, win)
    loudest = float(np.sqrt(np.mean(frames**2, axis=1)).max()) if n else 0.0
    if loudest <= 0 or 20 * np.log10(loudest) < SILENT_DBFS:
        raise InputError(f"{name}: the audio is silent; give a recording with speech")
    return audio16


def _cover(segs: list[Segment], duration: float) -> tuple[Segment, ...]:
    """Phones covering ``[0, duration)`` exactly: gaps and ends filled with silence, silences merged."""
    out: list[Segment] = []

    def push(label: str, start: float, end: float) -> None:
        if end - start <= 1e-9:
            return
        if out and out[-1].label == label == SILENCE:
            out[-1] = Segment(SILENCE, out[-1].start, end)
        else:
            out.append(Segment(label, start, end))

    t = 0.0
    for s in sorted(segs, key=lambda s: s.start):
        start = max(s.start, t)
        if start > t:
            push(SILENCE, t, start)
        end = min(s.end, duration)
        push(s.label, start, end)
        t = max(t, end)
    if t < duration:
        push(SILENCE, t, duration)
    return tuple(out)


_local = threading.local()


def default_aligner() -> Aligner:
    """This thread's aligner (decoders are costly to make and not thread-safe)."""
    aligner = getattr(_local, "aligner", None)
    if aligner is None:
        aligner = _local.aligner = Aligner()
    return aligner


def align_audio(audio: Audio, transcript: str, name: str = "audio") -> Timing:
    """Forced alignment of ``transcript`` to ``audio`` (see :meth:`Aligner.align`)."""
    return default_aligner().align(audio, transcript, name)


def recognize_phones(audio: Audio, name: str = "audio") -> Timing:
    """Phone recognition without a transcript (see :meth:`Aligner.recognize`)."""
    return default_aligner().recognize(audio, name)


def align_file(path: str | os.PathLike, transcript: str | None) -> Timing:
    """Align (or, with ``transcript=None``, recognise) the audio track of any media file."""
    audio = load_audio(path)
    name = Path(path).name
    return recognize_phones(audio, name) if transcript is None else align_audio(audio, transcript, name)
