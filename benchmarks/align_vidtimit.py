"""VidTIMIT fadg0: the two transcribed sentences align, the eight others get phones without a transcript.

Prints one JSON object: per clip the number of words/phones found and the real-time factor.

    .venv/bin/python benchmarks/align_vidtimit.py [--data ../shared/data/vidtimit_fadg0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from talkinghead.speech.align import default_aligner
from talkinghead.speech.audio import load_audio

TRANSCRIPTS = {
    "sa1": "She had your dark suit in greasy wash water all year.",
    "sa2": "Don't ask me to carry an oily rag like that.",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared/data/vidtimit_fadg0"))
    args = ap.parse_args()
    clips = sorted(p for p in Path(args.data).glob("*.mp4") if not p.stem.startswith("head"))
    if not clips:
        sys.exit(f"no sentence clips in {args.data}")
    aligner = default_aligner()
    results = {}
    total_time = total_audio = 0.0
    for clip in clips:
        audio = load_audio(clip)
        text = TRANSCRIPTS.get(clip.stem)
        t0 = time.perf_counter()
        try:
            timing = aligner.align(audio, text, clip.name) if text else aligner.recognize(audio, clip.name)
        except Exception as exc:  # a benchmark reports every failure
            results[clip.stem] = {"error": str(exc)}
            continue
        dt = time.perf_counter() - t0
        total_time += dt
        total_audio += audio.duration
        spoken = timing.phone_labels(spoken_only=True)
        results[clip.stem] = {
            "mode": "align" if text else "recognize",
            "words": len(timing.words),
            "expected_words": len(text.split()) if text else None,
            "phones": len(spoken),
            "phone_sequence": " ".join(spoken) if not text else None,
            "rtf": round(dt / audio.duration, 4),
        }
        print(f"{clip.name}: {len(spoken)} phones", file=sys.stderr)
    ok = all("error" not in r and r["phones"] > 0 for r in results.values())
    aligned = all(
        results[k].get("words") == results[k].get("expected_words") for k in TRANSCRIPTS if k in results
    )
    print(
        json.dumps(
            {
                "benchmark": "align_vidtimit",
                "clips": len(clips),
                "all_ok": ok and aligned,
                "rtf": round(total_time / total_audio, 4),
                "results": results,
            }
        )
    )


if __name__ == "__main__":
    main()
