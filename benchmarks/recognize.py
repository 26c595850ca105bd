"""Speech without a transcript: how close do recognised phones come to the transcript's alignment?

For every clip with a known transcript (GRID s1 dev: the words of its ``.align`` file; VidTIMIT
fadg0 ``sa1``, ``sa2``), the reference is the forced alignment of the true transcript. Against it,
at the video frame rate (25 fps), the phone recognition from the audio alone
(:meth:`Aligner.recognize`: what ``build`` and ``say --audio`` do without a transcript).

Printed per corpus: the share of frames whose viseme (Table 2.1) agrees with the reference (all
frames, and the frames the reference labels speech), the share of reference p/b/m frames labelled
p/b/m (the closures the head must show), and the real-time factor. Prints one JSON object.

    .venv/bin/python benchmarks/recognize.py [--grid ../shared/data/grid_s1/dev] [--vidtimit ...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from talkinghead.analysis.recordings import read_grid_align
from talkinghead.speech.align import Aligner
from talkinghead.speech.audio import load_audio
from talkinghead.speech.phones import PHONE_VISEME
from talkinghead.speech.timing import SILENCE, Timing

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
VIDTIMIT = {
    "sa1": "She had your dark suit in greasy wash water all year.",
    "sa2": "Don't ask me to carry an oily rag like that.",
}
FPS = 25.0
BILABIAL = ("p", "b", "m")


def frames(timing: Timing, n: int) -> np.ndarray:
    return np.asarray(timing.phones_at_frames(FPS, n))


def compare(ref: np.ndarray, hyp: np.ndarray) -> dict[str, float]:
    rv = np.array([PHONE_VISEME[p] for p in ref])
    hv = np.array([PHONE_VISEME[p] for p in hyp])
    speech = ref != SILENCE
    bil = np.isin(ref, BILABIAL)
    return {
        "viseme_agreement": float(np.mean(rv == hv)),
        "viseme_agreement_speech": float(np.mean((rv == hv)[speech])),
        "bilabial_frames": int(bil.sum()),
        "bilabial_found": int(np.isin(hyp[bil], BILABIAL).sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(DATA / "grid_s1" / "dev"))
    ap.add_argument("--vidtimit", default=str(DATA / "vidtimit_fadg0"))
    args = ap.parse_args()
    corpora = {
        "grid_s1_dev": [
            (p, read_grid_align(p.with_suffix(".align"))) for p in sorted(Path(args.grid).glob("*.mpg"))
        ],
        "vidtimit_fadg0": [(Path(args.vidtimit) / f"{k}.mp4", t) for k, t in VIDTIMIT.items()],
    }
    aligner = Aligner()
    out: dict = {"benchmark": "recognize", "fps": FPS}
    for corpus, clips in corpora.items():
        rows: list[dict[str, float]] = []
        seconds = audio_s = 0.0
        for path, text in clips:
            audio = load_audio(path)
            n = round(audio.duration * FPS)
            ref = frames(aligner.align(audio, text, path.name), n)
            t0 = time.perf_counter()
            rec = aligner.recognize(audio, path.name)
            seconds += time.perf_counter() - t0
            audio_s += audio.duration
            rows.append(compare(ref, frames(rec, n)))
        bil = sum(x["bilabial_frames"] for x in rows)
        res = {
            "clips": len(clips),
            "audio_seconds": round(audio_s, 1),
            "viseme_agreement": round(float(np.mean([x["viseme_agreement"] for x in rows])), 4),
            "viseme_agreement_speech": round(float(np.mean([x["viseme_agreement_speech"] for x in rows])), 4),
            "bilabial_frames_found": round(sum(x["bilabial_found"] for x in rows) / bil, 4) if bil else None,
            "real_time_factor": round(seconds / audio_s, 3),
        }
        out[corpus] = res
    print(json.dumps(out))


if __name__ == "__main__":
    main()
