"""`talkinghead serve` live sessions: latency from a ``say`` to the first speaking frame at the client,
frames per second received, and how sound and picture line up at the receiver, through a real server
(started as a user would, on 127.0.0.1) and real aiortc clients (``tests/live_client.py``).

Each of ``--clients`` clients (at once, each its own session) opens a session, receives for 2 s, then
says ``--utterances`` short sentences one after another (each after the one before has finished and
1 s of rest). Printed as one JSON object:

- ``latency_audio_ms``: from sending ``say`` to the arrival of the first audio frame louder than
  resting (s16 RMS > 300; resting is digital silence): what a listener hears. Median, p95, max.
- ``latency_event_ms``: from sending ``say`` to the arrival of the ``started`` event, which is sent
  when its frame is taken by the media clock (the picture follows through the encoder and network).
- ``fps``: pictures received per second over each whole session (the speaker's rate is 25).
- ``av_arrival_skew_ms``: at each picture's arrival, the newest audio pts minus that picture's pts
  (both as seconds on the receiver's clocks, which start at the session's first frame): how far
  ahead the sound is delivered. Median and the largest magnitude.
- ``av_content_offset_ms``: per utterance, the receiver pts of the first loud audio frame minus the
  time its first word starts in the picture (``started.time`` + the word's start): the sound against
  the frames it belongs to (20 ms audio frames bound its resolution). Median and largest magnitude.

With ``--minutes M`` the clients go on saying sentences for M minutes, and the content offset of the
last minute is printed too (does it drift?).

    TALKINGHEAD_CACHE=/tmp/live-cache .venv/bin/python benchmarks/live.py [--clients 1] [--utterances 10] [--minutes 0]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from live_client import LiveClient
from serve import served

TEXTS = ["Hello there.", "How are you today?", "Nice to meet you.", "It is a lovely day.", "Thank you."]
LOUD = 300.0


def summary(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    if not v:
        return {}
    return {"n": len(v), "median": round(statistics.median(v), 1), "p95": round(v[min(len(v) - 1, round(0.95 * (len(v) - 1)))], 1),
            "max": round(v[-1], 1)}  # fmt: skip


def spread(values: list[float]) -> dict[str, float]:
    return {"median": round(statistics.median(values), 1), "max_abs": round(max(map(abs, values)), 1)}


async def one_client(url: str, utterances: int, minutes: float) -> dict[str, list[float]]:
    c = LiveClient(url, None)
    r = await c.offer()
    r.raise_for_status()
    await c.receiving()
    await c.control()
    await c.event("ready")
    await asyncio.sleep(2.0)
    out: dict[str, list[float]] = {"audio": [], "event": [], "content": [], "late": []}
    begun = time.monotonic()
    i = 0
    while i < utterances or time.monotonic() - begun < 60 * minutes:
        sent = await c.send({"say": TEXTS[i % len(TEXTS)]})
        i += 1
        t_start, started = await c.event("started", sent)
        uid = started["utterance"]
        _, word = await c.event("word", sent, utterance=uid)
        await c.event("finished", sent, utterance=uid)
        await asyncio.sleep(1.0)
        heard = c.loud_after(sent, LOUD)
        out["event"].append(1000 * (t_start - sent))
        if heard is not None:
            out["audio"].append(1000 * (heard - sent))
            pts = next(p for t, p, rms in c.audio if t == heard and rms > LOUD)
            out["content"].append(1000 * (pts / 48_000 - (started["time"] + word["start"])))
            if minutes and time.monotonic() - begun > 60 * (minutes - 1):
                out["late"].append(out["content"][-1])
    await c.close()
    video, audio = c.video, c.audio
    out["fps"] = [(len(video) - 1) / (video[-1][0] - video[0][0])]
    skew, k = [], 0
    for t, pts, _ in video:
        while k + 1 < len(audio) and audio[k + 1][0] <= t:
            k += 1
        if audio and audio[k][0] <= t:
            skew.append(1000 * (audio[k][1] / 48_000 - pts / 90_000))
    out["skew"] = skew
    return out


async def run(url: str, clients: int, utterances: int, minutes: float) -> dict:
    results = await asyncio.gather(*(one_client(url, utterances, minutes) for _ in range(clients)))
    merged = {k: [x for r in results for x in r[k]] for k in results[0]}
    return {
        "clients": clients,
        "utterances_each": utterances,
        "latency_audio_ms": summary(merged["audio"]),
        "latency_event_ms": summary(merged["event"]),
        "fps": [round(f, 2) for f in merged["fps"]],
        "av_arrival_skew_ms": spread(merged["skew"]),
        "av_content_offset_ms": spread(merged["content"]),
        **(
            {
                "minutes": minutes,
                "utterances": len(merged["content"]),
                "av_content_offset_ms_last_minute": spread(merged["late"]),
            }
            if minutes
            else {}
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clients", type=int, default=1, help="sessions at once (default 1)")
    ap.add_argument("--utterances", type=int, default=10, help="sentences each client says (default 10)")
    ap.add_argument(
        "--minutes", type=float, default=0, help="go on saying sentences this long (a soak; default 0)"
    )
    args = ap.parse_args()
    with served("--sessions", str(args.clients)) as (url, _):
        result = asyncio.run(run(url, args.clients, args.utterances, args.minutes))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
