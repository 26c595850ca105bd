"""`talkinghead serve` live sessions: latency from a ``say`` to the first speaking frame at the client,
frames per second received, and how sound and picture line up at the receiver, through a real server
(started as a user would, on 127.0.0.1) and real aiortc clients (``tests/live_client.py``).

Each of ``--clients`` clients (at once, each its own session) opens a session, receives for 2 s, then
says ``--utterances`` short sentences one after another (each after the one before has finished and
1 s of rest). Printed as one JSON object:

- ``latency_video_ms``: from sending ``say`` to the arrival of the utterance's first picture (the
  first received with a pts at or after the ``started`` event's): the first speaking frame received.
  Median, p95, max.
- ``latency_audio_ms``: from sending ``say`` to the arrival of the first audio frame louder than
  resting (s16 RMS > 300; resting is digital silence): what a listener hears. Median, p95, max.
- ``latency_event_ms``: from sending ``say`` to the arrival of the ``started`` event, which is sent
  when its frame is taken by the media clock (the picture follows through the encoder and network).
- ``fps``: pictures received per second over each whole session (the speaker's rate is 25).
- ``stalls``: per session, the longest wait between two pictures (ms), how many waits were over
  120 ms (three frames), and how many were freezes as WebRTC's statistics count them (webrtc-stats
  ``freezeCount``, :func:`freezes`: a wait of at least three times the mean of the last 30 waits, it
  among them, and at least that mean + 150 ms: about 195 ms at 25 frames/s), here on arrival, before
  any jitter buffer;
  ``audio_continuity``: audio frames received over those due (50 a second).
- ``av_arrival_skew_ms``: at each picture's arrival, the newest audio pts minus that picture's pts
  (both as seconds on the receiver's clocks, which start at the session's first frame): how far
  ahead the sound is delivered. Median and the largest magnitude.
- ``av_content_offset_ms``: per utterance, the receiver pts of the first loud audio frame minus the
  time its first word starts in the picture (``started.time`` + the word's start): the sound against
  the frames it belongs to (20 ms audio frames bound its resolution). Median and largest magnitude.
- ``av_onset_offset_ms``: per utterance, the receiver pts of its first loud sample (s16 ≥ 1024, to the
  sample) minus the server's time for it (``started.sound``, on the clock the pictures' pts count):
  how far the sound lands from where the server put it among the pictures. Opus delays it by a few
  ms. Median and largest magnitude.

With ``--minutes M`` the clients go on saying sentences for M minutes, and both offsets of the last
minute are printed too (do they drift?). With ``--extra N``, N more clients offer while the
sessions stream (the server admits ``--clients``): ``over_capacity`` gives their answers (503 with
``Retry-After`` expected) and, for each, the longest wait between pictures any admitted session had
from the offer until a second after its answer (did they notice?).
``--speaker NAME=DIR`` serves that database (as well as the default speaker) and the clients ask for it.
``--interrupts N``: each client then says N long sentences and interrupts each 1.2 s after it started:
the time to its ``finished`` event, the longest wait between pictures after it (a stall while the head
goes back to rest), and how long loud sound went on after the frame shown at the interrupt.

    TALKINGHEAD_CACHE=/tmp/live-cache .venv/bin/python benchmarks/live.py [--clients 1] [--utterances 20] \
        [--minutes 0] [--extra 0] [--speaker NAME=DIR] [--interrupts 0]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from live_client import LiveClient
from serve import served

LONG = "This is a long sentence that is going to be interrupted well before its end, I promise you."
TEXTS = ["Hello there.", "How are you today?", "Nice to meet you.", "It is a lovely day.", "Thank you."]
LOUD = 300.0


def summary(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    if not v:
        return {}
    return {"n": len(v), "median": round(statistics.median(v), 1), "p95": round(v[min(len(v) - 1, round(0.95 * (len(v) - 1)))], 1),
            "max": round(v[-1], 1)}  # fmt: skip


def freezes(arrivals: list[float]) -> int:
    """Waits between pictures that are freezes by the webrtc-stats definition of ``freezeCount``: at
    least max(3·m, m + 150 ms), m the mean of the last 30 waits (the wait itself among them, as
    libwebrtc counts), judged once 5 waits are known."""
    waits = np.diff(arrivals)
    count = 0
    for k in range(5, len(waits)):
        m = float(waits[max(0, k - 29) : k + 1].mean())
        count += bool(waits[k] >= max(3 * m, m + 0.150))
    return count


def spread(values: list[float]) -> dict[str, float]:
    return {"median": round(statistics.median(values), 1), "max_abs": round(max(map(abs, values)), 1)}


async def one_client(
    url: str, utterances: int, minutes: float, speaker: str | None, interrupting: int = 0
) -> dict[str, list[float]]:
    c = LiveClient(url, None)
    r = await c.offer(speaker)
    r.raise_for_status()
    await c.receiving()
    await c.control()
    await c.event("ready")
    await asyncio.sleep(2.0)
    out: dict[str, list[float]] = {"audio": [], "event": [], "video": [], "content": [], "late": [], "onset": [], "late_onset": []}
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
        onset = c.onset_after(started["sound"])
        if onset is not None:
            out["onset"].append(1000 * (onset - started["sound"]))
        shown = next((t for t, pts, _ in c.video if t >= sent and pts >= started["pts"]), None)
        if shown is not None:
            out["video"].append(1000 * (shown - sent))
        if heard is not None:
            out["audio"].append(1000 * (heard - sent))
            pts = next(p for t, p, rms in c.audio if t == heard and rms > LOUD)
            out["content"].append(1000 * (pts / 48_000 - (started["time"] + word["start"])))
            if minutes and time.monotonic() - begun > 60 * (minutes - 1):
                out["late"].append(out["content"][-1])
                if onset is not None:
                    out["late_onset"].append(out["onset"][-1])
    out["stop"], out["after_stop"], out["quiet"] = await interrupts(c, interrupting)
    await c.close()
    video, audio = c.video, c.audio
    arrivals = [t for t, _, _ in video]
    out["fps"] = [(len(video) - 1) / (arrivals[-1] - arrivals[0])]
    waits = np.diff(arrivals)
    out["stall_max"] = [1000 * float(waits.max())]
    out["stalls"] = [float((waits > 0.12).sum())]
    out["freezes"] = [float(freezes(arrivals))]
    out["arrivals"] = arrivals
    out["audio_continuity"] = [len(audio) / (50 * (audio[-1][0] - audio[0][0]) + 1)]
    skew, k = [], 0
    for t, pts, _ in video:
        while k + 1 < len(audio) and audio[k + 1][0] <= t:
            k += 1
        if audio and audio[k][0] <= t:
            skew.append(1000 * (audio[k][1] / 48_000 - pts / 90_000))
    out["skew"] = skew
    return out


async def interrupts(c: LiveClient, n: int) -> tuple[list[float], list[float], list[float]]:
    """``n`` long sentences, each interrupted 1.2 s after it started: the ms from ``interrupt`` sent
    to its ``finished`` event, the longest wait between two pictures in the 1.5 s after it, and the
    ms (on the stream's clock) from the frame shown at the interrupt to the last loud audio frame."""
    stop, after, quiet = [], [], []
    for _ in range(n):
        sent = await c.send({"say": LONG})
        _, started = await c.event("started", sent)
        await asyncio.sleep(1.2)
        asked = await c.send({"interrupt": True})
        t_stop, stopped = await c.event("finished", asked, utterance=started["utterance"])
        await asyncio.sleep(1.5)
        stop.append(1000 * (t_stop - asked))
        arrivals = [t for t, _, _ in c.video if t > asked]
        after.append(1000 * float(np.diff(arrivals).max()))
        loud = [pts / 48_000 for t, pts, rms in c.audio if t > asked - 0.5 and rms > LOUD]
        quiet.append(1000 * max(0.0, max(loud, default=stopped["time"]) - stopped["time"]))
        await asyncio.sleep(0.5)
    return stop, after, quiet


async def over_capacity(url: str, extra: int, speaker: str | None) -> list[dict]:
    """``extra`` more offers, one after another, while the sessions stream: their status, Retry-After
    and when each was sent and answered."""
    await asyncio.sleep(5.0)
    answers = []
    for _ in range(extra):
        c = LiveClient(url, None)
        sent = time.monotonic()
        r = await c.offer(speaker)
        answers.append({"status": r.status_code, "retry_after": r.headers.get("Retry-After"),
                        "during": (sent, time.monotonic() + 1.0)})  # fmt: skip
        await c.close()
        await asyncio.sleep(1.0)
    return answers


def longest_wait(arrivals: list[float], during: tuple[float, float]) -> float:
    """The longest wait (ms) between pictures that ends within ``during``."""
    t = np.array(arrivals)
    k = np.flatnonzero((t[1:] >= during[0]) & (t[1:] <= during[1])) + 1
    return round(1000 * float((t[k] - t[k - 1]).max()), 1) if len(k) else float("nan")


async def run(
    url: str, clients: int, utterances: int, minutes: float, extra: int, speaker: str | None, interrupting: int = 0
) -> dict:
    tasks = [one_client(url, utterances, minutes, speaker, interrupting) for _ in range(clients)]
    *results, refused = await asyncio.gather(*tasks, over_capacity(url, extra, speaker))
    for answer in refused:
        during = answer.pop("during")
        answer["admitted_longest_wait_ms"] = max(longest_wait(r["arrivals"], during) for r in results)
    merged = {k: [x for r in results for x in r[k]] for k in results[0] if k != "arrivals"}
    return {
        "clients": clients,
        "speaker": speaker or "default",
        "utterances_each": utterances,
        "latency_video_ms": summary(merged["video"]),
        "latency_audio_ms": summary(merged["audio"]),
        "latency_event_ms": summary(merged["event"]),
        "fps": [round(f, 2) for f in merged["fps"]],
        "stalls": [{"longest_ms": round(m), "over_120ms": int(n), "freezes": int(f)}
                   for m, n, f in zip(merged["stall_max"], merged["stalls"], merged["freezes"], strict=True)],
        "audio_continuity": [round(a, 3) for a in merged["audio_continuity"]],
        **({"over_capacity": refused} if extra else {}),
        **(
            {
                "interrupt_to_finished_ms": summary(merged["stop"]),
                "longest_picture_wait_after_interrupt_ms": summary(merged["after_stop"]),
                "sound_after_interrupt_ms": summary(merged["quiet"]),
            }
            if interrupting
            else {}
        ),
        "av_arrival_skew_ms": spread(merged["skew"]),
        "av_content_offset_ms": spread(merged["content"]),
        "av_onset_offset_ms": spread(merged["onset"]),
        **(
            {
                "minutes": minutes,
                "utterances": len(merged["content"]),
                "av_content_offset_ms_last_minute": spread(merged["late"]),
                "av_onset_offset_ms_last_minute": spread(merged["late_onset"]),
            }
            if minutes
            else {}
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clients", type=int, default=1, help="sessions at once (default 1)")
    ap.add_argument("--utterances", type=int, default=20, help="sentences each client says (default 20)")
    ap.add_argument(
        "--minutes", type=float, default=0, help="go on saying sentences this long (a soak; default 0)"
    )
    ap.add_argument("--extra", type=int, default=0, help="more clients than sessions, offering meanwhile")
    ap.add_argument("--speaker", help="NAME=DIR: serve this database and speak with it")
    ap.add_argument("--interrupts", type=int, default=0, help="long sentences each client interrupts at the end")
    args = ap.parse_args()
    options = ["--sessions", str(args.clients)]
    name = None
    if args.speaker:
        options += ["--speaker", args.speaker]
        name = args.speaker.split("=", 1)[0]
    with served(*options) as (url, _):
        result = asyncio.run(run(url, args.clients, args.utterances, args.minutes, args.extra, name, args.interrupts))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
