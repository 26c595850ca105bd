"""Log-mel spectra of speech, a few per video frame: the acoustic input of the audio lip model
(:mod:`talkinghead.speech.lipmodel`; not in the thesis, whose synthesis sees phones only).

Each video frame ``i`` (centre ``(i + 0.5) / fps``) gets :data:`SUBFRAMES` spectra at evenly spaced
times inside it, each of a Hann window of :data:`WINDOW_S` and :data:`BANDS` triangular mel bands
between :data:`FMIN` and :data:`FMAX` Hz, as ``log(energy + ε)``: one row of ``SUBFRAMES · BANDS``
numbers per frame. Sub-frames keep the timing within a frame (a closure's release, a burst).
"""

from __future__ import annotations

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio, resample

RATE = 16_000
"""Sample rate the spectra are computed at (other audio is resampled)."""
BANDS = 24
SUBFRAMES = 4
WINDOW_S = 0.025
FFT_SIZE = 512
FMIN, FMAX = 80.0, 7600.0
CHUNK = 4096
"""Windows transformed at once: bounds the temporaries for long recordings (4096 × 512 floats)."""


def _hz_to_mel(f: np.ndarray) -> np.ndarray:
    return 2595.0 * np.log10(1.0 + f / 700.0)


def _mel_to_hz(m: np.ndarray) -> np.ndarray:
    return 700.0 * (10.0 ** (m / 2595.0) - 1.0)


def mel_filterbank(bands: int = BANDS, n_fft: int = FFT_SIZE, rate: int = RATE) -> np.ndarray:
    """``(bands, n_fft // 2 + 1)`` triangular filters, evenly spaced on the mel scale."""
    edges = _mel_to_hz(np.linspace(_hz_to_mel(np.array(FMIN)), _hz_to_mel(np.array(FMAX)), bands + 2))
    bins = np.floor((n_fft + 1) * edges / rate).astype(int)
    k = np.arange(n_fft // 2 + 1)
    fb = np.zeros((bands, len(k)))
    for i in range(bands):
        a, b, c = bins[i], bins[i + 1], bins[i + 2]
        rise = (k - a) / max(b - a, 1)
        fall = (c - k) / max(c - b, 1)
        fb[i] = np.where((k >= a) & (k < b), rise, np.where((k >= b) & (k < c), fall, 0.0))
    return fb


_FILTERS = mel_filterbank()
_WINDOW = np.hanning(round(WINDOW_S * RATE))


def frame_spectra(audio: Audio, fps: float, n: int) -> np.ndarray:
    """``(n, SUBFRAMES · BANDS)`` log-mel spectra of the video frames ``0 … n − 1`` of ``audio``
    (time 0 is the first frame's start). Time beyond the audio is silence (``log ε``)."""
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"frame rate {fps!r}: give a number > 0")
    if n < 0:
        raise InputError(f"frame count {n}: give a number >= 0")
    if audio.rate != RATE:
        audio = resample(audio, RATE)
    x = np.asarray(audio.samples, dtype=np.float64)
    win = len(_WINDOW)
    hop = RATE / (fps * SUBFRAMES)
    centres = np.round((np.arange(n * SUBFRAMES) + 0.5) * hop).astype(np.int64)
    starts = centres - win // 2
    padded = np.concatenate([np.zeros(win), x, np.zeros(win)])
    # a window past the end of the audio reads zeros: clip its start into the padding
    starts = np.clip(starts + win, 0, len(padded) - win)
    out = np.empty((len(starts), BANDS))
    offsets = np.arange(win)
    for i in range(0, len(starts), CHUNK):
        seg = padded[starts[i : i + CHUNK, None] + offsets] * _WINDOW
        power = np.abs(np.fft.rfft(seg, FFT_SIZE, axis=1)) ** 2
        out[i : i + CHUNK] = np.log(power @ _FILTERS.T + 1e-8)
    return out.reshape(n, SUBFRAMES * BANDS)


def utterance_normalised(spectra: np.ndarray) -> np.ndarray:
    """``(n, D)`` the spectra of one utterance with each column at zero mean and unit deviation over
    its frames (a column that never varies becomes 0): what differs between microphones, rooms and
    voices more than between sounds is taken out, for models that must hear anyone."""
    s = np.asarray(spectra, dtype=np.float64)
    if s.ndim != 2:
        raise InputError(f"spectra of shape {s.shape}; give (frames, bands)")
    if len(s) == 0:
        return s.copy()
    sd = s.std(axis=0)
    return (s - s.mean(axis=0)) / np.where(sd > 1e-6, sd, 1.0)
