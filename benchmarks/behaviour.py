"""A fingerprint of what the commands produce, to show that a change of structure changed no behaviour.

Runs the command line of whichever ``talkinghead`` is importable (set ``PYTHONPATH=OTHER/src`` to
fingerprint another checkout) and prints JSON with:

* ``database``: a speaker database built from the first ``--clips`` GRID s1 train clips: a digest of
  every column of ``frames.parquet`` and ``timings.parquet``, of every array of every model in
  ``models/``, of the mouth images and of ``speaker.json`` (without its creation time);
* ``say``: a fixed text said by that database and by ``--speaker`` (the seeded voice makes it
  reproducible): frame count and a digest of the decoded frames and of the audio samples;
* ``evaluate``: ``talkinghead evaluate --json`` of ``grid_s1/dev`` against ``--speaker``: the
  summary figures of every method and the composite figures, as printed.

``--compare A.json B.json`` prints what differs between two fingerprints and exits 1 if anything does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow.parquet as pq
import zarr

DATA = Path(os.environ.get("TALKINGHEAD_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
TEXT = "Place blue at a one soon. Nice to meet you, and thank you for listening."


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:20]


def _cli(*args: str) -> str:
    proc = subprocess.run([sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"talkinghead {' '.join(args)} failed:\n{proc.stderr[-3000:]}")
    return proc.stdout


def _table_digests(path: Path) -> dict[str, str]:
    table = pq.read_table(path)
    out = {}
    for name in table.column_names:
        values = table.column(name).to_pylist()
        out[name] = _digest(json.dumps(values, default=str).encode())
    return out


def database_fingerprint(db: Path) -> dict[str, Any]:
    meta = json.loads((db / "speaker.json").read_text())
    meta.pop("created", None)
    for s in meta.get("sources", []):  # the clips are linked from a temporary folder
        s["source"] = Path(s["source"]).name
    for b in meta.get("backgrounds", []):
        b["video"] = Path(b["video"]).name
    models = {}
    for npz in sorted((db / "models").glob("*.npz")):
        with np.load(npz) as arrays:
            models[npz.stem] = {
                k: _digest(np.ascontiguousarray(arrays[k]).tobytes()) for k in sorted(arrays.files)
            }
    mouths = zarr.open_group(str(db / "mouths.zarr"), mode="r")
    return {
        "frames": _table_digests(db / "frames.parquet"),
        "timings": _table_digests(db / "timings.parquet"),
        "models": models,
        "mouths": {k: _digest(np.asarray(mouths[k][:]).tobytes()) for k in sorted(mouths.array_keys())},
        "speaker_json": _digest(json.dumps(meta, sort_keys=True).encode()),
    }


def video_fingerprint(video: Path) -> dict[str, Any]:
    frames, audio = hashlib.sha256(), hashlib.sha256()
    n = 0
    with av.open(str(video)) as c:
        for frame in c.decode(video=0):
            frames.update(frame.to_ndarray(format="rgb24").tobytes())
            n += 1
    with av.open(str(video)) as c:
        for frame in c.decode(audio=0):
            audio.update(frame.to_ndarray().tobytes())
    return {"frames": n, "video": frames.hexdigest()[:20], "audio": audio.hexdigest()[:20]}


def fingerprint(work: Path, speaker: str, clips: int) -> dict[str, Any]:
    train = DATA / "grid_s1" / "train"
    rec = work / "recordings"
    rec.mkdir()
    for video in sorted(train.glob("*.mpg"))[:clips]:
        for part in (video, video.with_suffix(".align")):
            (rec / part.name).symlink_to(part)
    db = work / "db"
    print(f"building {clips} clips …", file=sys.stderr)
    _cli("build", str(rec), "-o", str(db), "--workers", "2")
    out: dict[str, Any] = {"database": database_fingerprint(db), "say": {}}
    for name, spk in (("clips", str(db)), ("speaker", speaker)):
        print(f"say on {name} …", file=sys.stderr)
        video = work / f"say_{name}.mp4"
        _cli("say", TEXT, "--speaker", spk, "-o", str(video))
        out["say"][name] = video_fingerprint(video)
    print("evaluate grid_s1/dev …", file=sys.stderr)
    report = json.loads(_cli("evaluate", "--speaker", speaker, str(DATA / "grid_s1" / "dev"), "--json"))
    out["evaluate"] = {"summary": report["summary"], "composite": report.get("composite"),
                       "recordings": report["recordings"]}  # fmt: skip
    return out


def _differences(a: Any, b: Any, where: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        diffs = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                diffs.append(f"{where}/{k}: only in {'B' if k not in a else 'A'}")
            else:
                diffs += _differences(a[k], b[k], f"{where}/{k}")
        return diffs
    return [] if a == b else [f"{where}: {a!r} vs {b!r}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train", help="GRID s1 train database")
    ap.add_argument("--clips", type=int, default=20, help="GRID s1 train clips of the database built here")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two fingerprints instead")
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(Path(p).read_text()) for p in args.compare)
        diffs = _differences(a, b)
        print(json.dumps({"identical": not diffs, "differences": diffs}, indent=2))
        sys.exit(1 if diffs else 0)
    if not (DATA / "grid_s1").is_dir():
        sys.exit(f"{DATA / 'grid_s1'}: not found; set TALKINGHEAD_DATA to the shared data folder")
    with tempfile.TemporaryDirectory(prefix="behaviour-") as tmp:
        print(json.dumps(fingerprint(Path(tmp), args.speaker, args.clips), indent=2))


if __name__ == "__main__":
    main()
