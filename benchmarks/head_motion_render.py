"""Issue 20's acceptance figures of the moving head: seams on morphed frames, `say`'s speed, the idle generator.

1. **Seams** (``seams``; per database ``NAME=DIR``, ``default`` the built-in speaker): the ~10 s text of
   ``benchmarks/say.py``, ``--repeat`` times over (default 3, for more joins), is synthesized with
   flexible head motion through the library (:class:`~talkinghead.synthesis.pipeline.Synthesizer`),
   and every frame the renderer pastes is measured against the background frame it was pasted on
   (``Renderer.render_frame`` is wrapped, so exactly what ``say`` renders is seen; a background piece
   is a morph when its utterance is ``a>b``, :func:`~talkinghead.synthesis.backdrop.morph_pieces`).
   Residuals per frame, then their means over the morphed (transition) frames, over the recorded
   frames of the same render (``recorded``) and over the recorded frames within 6 output frames of
   a morphed one (``recorded_near``: the same windows, just before or after a join); morphed /
   recorded is the acceptance (≤ 1: morphed no worse), with the standard errors and
   ``z`` = (morphed − recorded) / their combined standard error (frames are correlated, so it
   understates the noise):

   * ``edge_sector_de``: in the output frame, the rim just inside the pasting alpha's edge (frame
     alpha ≥ ½, within 4 px of where it is < ½; :meth:`Renderer.frame_alpha`), cut in 8 angular
     sectors; per sector the CIELAB ΔE between the mean colour of the composite and the mean colour
     of the background frame there (a systematic colour step at the seam), mean over sectors;
   * ``edge_pixel_de``: the mean per-pixel ΔE between composite and background over the same rim
     (also sees texture and misplacement: a mouth pasted at the wrong pose on a morph);
   * ``seam_step_excess``: the measure of :mod:`talkinghead.evaluate.composite` (its bands at the
     pasting region's edge in the normalized mouth view, at the pose the mouth was pasted with):
     per sector the ΔE between the composite's inside − outside step and the background frame's own,
     mean over sectors; and ``seam_excess``, that module's figure against the mean step of all the
     render's background frames;
   * ``face_sharpness`` (not an acceptance figure): the Laplacian variance of the background frame
     around the pasted region, outside it: a morph blends two warped frames, so the face the mouth
     meets may be softer than the mouth.

   ``--sheets DIR`` writes ``DIR/NAME_morphs.png``: 6 morphed frames (the middle one of each of the first
   6 joins; crops around the pasted region), each beside the first recorded frame after its join,
   labelled with the output frame (and the morphed frame's place in its join).
2. **Speed** (``speed``): the CLI's ``say`` of that text on ``--speed-speaker`` (GRID s1) with
   ``--head-motion flexible`` and ``repeated``, alternating, ``--runs`` of each: wall / audio per run
   (acceptance ≤ 0.5 with head motion); whether flexible fell back (its warning) is reported.
3. **Idle** (``idle``; ``--idle`` databases): ``Synthesizer.resting_frames(n)`` for ``--idle-frames``
   frames, twice (the second continues the first), frames per second (acceptance ≥ 50), then the
   first frame of the next plan (a short text): its pixel (mean |Δ| grey levels, whole frame) and
   raw pose difference (rotation °, translation) from the last resting frame, against the
   consecutive-frame differences inside the resting frames. Below 50 frames/s, a cProfile of one
   more run lists where the time goes (ms per frame, by cumulative time).

Prints one JSON object (progress on stderr). The machine is shared: timings are paired runs.

    PYTHONPATH=src .venv/bin/python benchmarks/head_motion_render.py default \\
        vidtimit=/tmp/i18/db_fadg0_prior obama=/tmp/i18/db_obama_prior \\
        --speed-speaker /tmp/talkinghead-bench/grid_train --idle default vidtimit=/tmp/i18/db_fadg0_prior \\
        --sheets /tmp/hm_sheets
"""

from __future__ import annotations

import argparse
import cProfile
import io
import itertools
import json
import pstats
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.evaluate.composite import (
    MEASURE_INTER,
    FrameMeasures,
    look_reference,
    measure_view,
    seam_bands,
    summarise,
)
from talkinghead.synthesis.pipeline import Synthesizer
from talkinghead.synthesis.render import Background

TEXT = (
    "Good morning. Place the blue box by the window, and set the green one again at nine. "
    "Bin red at b four now, then lay white with m two soon. <break time='400ms'/> "
    "Thank you for listening; I will see you later."
)
"""The ~10 s text of ``benchmarks/say.py``."""
NEXT_TEXT = "Hello there, good to see you."
"""The short text spoken after the resting frames."""
RIM = 4
"""Width (frame pixels) of the rim just inside the pasting alpha's edge."""
SECTORS = 8
NEAR = 6
"""Output frames either side of a morphed frame whose recorded frames are its near reference."""


def open_named(item: str) -> tuple[str, Speaker]:
    name, _, path = item.partition("=")
    if not path:
        if name != "default":
            sys.exit(f"{item}: give NAME=DIR, or 'default' for the built-in speaker")
        from talkinghead.studio.default import open_default_speaker

        return name, open_default_speaker()
    return name, open_speaker(path)


def _lab(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb.astype(np.float32) * np.float32(1.0 / 255.0), cv2.COLOR_RGB2Lab)


def _mean_sem(v: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of the finite values of ``v`` (NaN, NaN without any)."""
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    sem = float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan")
    return round(float(v.mean()), 3), round(sem, 3)


def _ratio(a: float, b: float) -> float:
    return round(a / b, 3) if np.isfinite(a) and np.isfinite(b) and b > 0 else float("nan")


def face_sharpness(background: np.ndarray, alpha: np.ndarray) -> float:
    """The variance of the Laplacian of the grey background frame around the pasted region (its box
    grown by half on every side), outside it: how sharp the face a mouth is pasted onto is (a morph
    blends two warped frames)."""
    ys, xs = np.nonzero(alpha > 0.01)
    if len(ys) < 50:
        return float("nan")
    cy, cx = (ys.max() + ys.min()) // 2, (xs.max() + xs.min()) // 2
    half = int(0.75 * max(ys.max() - ys.min(), xs.max() - xs.min())) + 4
    y0, x0 = max(cy - half, 0), max(cx - half, 0)
    grey = cv2.cvtColor(background[y0 : cy + half, x0 : cx + half], cv2.COLOR_RGB2GRAY)
    lap = cv2.Laplacian(grey.astype(np.float32), cv2.CV_32F)
    outside = alpha[y0 : cy + half, x0 : cx + half] <= 0.01
    return float(lap[outside].var())


def edge_residuals(composite: np.ndarray, background: np.ndarray, alpha: np.ndarray) -> tuple[float, float]:
    """``(edge_sector_de, edge_pixel_de)`` of one output frame (see the module docstring); NaN when
    nothing was pasted."""
    ys, xs = np.nonzero(alpha > 0.01)
    if len(ys) < 50:
        return float("nan"), float("nan")
    y0, y1 = max(ys.min() - RIM - 1, 0), ys.max() + RIM + 2
    x0, x1 = max(xs.min() - RIM - 1, 0), xs.max() + RIM + 2
    a = alpha[y0:y1, x0:x1]
    inside = (a >= 0.5).astype(np.uint8)
    dist = cv2.distanceTransform(np.pad(inside, 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
    rim = (inside > 0) & (dist <= RIM)
    if rim.sum() < 50:
        return float("nan"), float("nan")
    diff = _lab(composite[y0:y1, x0:x1]) - _lab(background[y0:y1, x0:x1])
    pixel = float(np.linalg.norm(diff[rim], axis=1).mean())
    gy, gx = np.nonzero(inside)
    cy, cx = gy.mean(), gx.mean()
    ry, rx = np.nonzero(rim)
    sector = np.minimum(
        ((np.arctan2(ry - cy, rx - cx) + np.pi) / (2 * np.pi) * SECTORS).astype(int), SECTORS - 1
    )
    d = diff[rim]
    per = [np.linalg.norm(d[sector == k].mean(axis=0)) for k in range(SECTORS) if (sector == k).sum() >= 12]
    return float(np.mean(per)), pixel


class SeamProbe:
    """Wraps a synthesizer's ``render_frame`` and measures every frame pasted on a moving background."""

    def __init__(self, synth: Synthesizer, sheet_tiles: int = 12):
        self.synth = synth
        r = synth.renderer
        f = synth.speaker.frames
        self.bands = seam_bands(r.paste_alpha, r.normalizer.face, f.landmarks[f.valid])
        self.rows: list[dict] = []
        self.seam_c: list[np.ndarray] = []
        self.seam_b: list[np.ndarray] = []
        self.tiles: list[tuple[np.ndarray, str]] = []
        self.sheet_tiles = sheet_tiles
        self._after: str | None = None  # a tile waits for the next recorded frame
        self._orig = r.render_frame
        r.render_frame = self._render  # type: ignore[method-assign]

    def _render(self, j, rgb, alpha, *, background: Background | None = None, out=None):
        frame = self._orig(j, rgb, alpha, background=background, out=out)
        if background is None:
            return frame
        r = self.synth.renderer
        morphed = ">" in background.utterance
        bg = background.frames[j]
        fa = r.frame_alpha(j, alpha, background)
        sector_de, pixel_de = edge_residuals(frame, bg, fa)
        pose = background.pose(j)
        seam_c = seam_b = np.full((self.bands.sectors, 3), np.nan)
        if pose is not None:
            norm = r.normalizer
            vc, vis = norm.view(frame, pose, MEASURE_INTER)
            vb, _ = norm.view(bg, pose, MEASURE_INTER)
            seam_c = measure_view(vc, vis, self.bands)[0]
            seam_b = measure_view(vb, vis, self.bands)[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            step = float(np.nanmean(np.linalg.norm(seam_c - seam_b, axis=1)))
        self.rows.append({"morphed": morphed, "edge_sector_de": sector_de, "edge_pixel_de": pixel_de,
                          "seam_step_excess": step, "face_sharpness": face_sharpness(bg, fa)})  # fmt: skip
        self.seam_c.append(seam_c)
        self.seam_b.append(seam_b)
        i = len(self.rows) - 1
        want = len(self.tiles) < self.sheet_tiles
        if morphed and want and self._after is None and j == len(background) // 2:
            self.tiles.append((self._crop(frame, fa), f"{i} morph {j + 1}/{len(background)}"))
            self._after = "wait"
        elif not morphed and self._after == "wait":
            self.tiles.append((self._crop(frame, fa), f"{i} rec"))
            self._after = None
        return frame

    @staticmethod
    def _crop(frame: np.ndarray, alpha: np.ndarray, size: int = 256) -> np.ndarray:
        """The pasted region and the face just around it (its box grown by half on every side)."""
        ys, xs = np.nonzero(alpha > 0.01)
        if len(ys) == 0:
            return cv2.resize(frame, (size, size))
        cy, cx = (ys.max() + ys.min()) // 2, (xs.max() + xs.min()) // 2
        half = int(0.75 * max(ys.max() - ys.min(), xs.max() - xs.min())) + 4
        y0, x0 = max(cy - half, 0), max(cx - half, 0)
        crop = np.ascontiguousarray(frame[y0 : cy + half, x0 : cx + half])
        return cv2.resize(crop, (size, size), interpolation=cv2.INTER_CUBIC)

    def report(self) -> dict:
        keys = ("edge_sector_de", "edge_pixel_de", "seam_step_excess")
        morphed = np.array([r["morphed"] for r in self.rows])
        near = np.zeros_like(morphed)  # recorded frames within NEAR output frames of a morphed one
        for i in np.flatnonzero(morphed):
            near[max(i - NEAR, 0) : i + NEAR + 1] = True
        near &= ~morphed
        out: dict = {"frames": len(self.rows), "morphed_frames": int(morphed.sum()),
                     "recorded_near_frames": int(near.sum())}  # fmt: skip
        for k in (*keys, "face_sharpness"):
            v = np.array([r[k] for r in self.rows], np.float64)
            m, rec, nr = (_mean_sem(v[sel]) for sel in (morphed, ~morphed, near))
            z = (m[0] - rec[0]) / np.hypot(m[1], rec[1]) if m[1] > 0 else float("nan")
            out[k] = {"morphed": m[0], "recorded": rec[0], "ratio": _ratio(m[0], rec[0]),
                      "recorded_near": nr[0], "ratio_near": _ratio(m[0], nr[0]),
                      "sem_morphed": m[1], "sem_recorded": rec[1], "z": round(float(z), 2)}  # fmt: skip
        # the module's seam excess: each composite's step against the mean step of the backgrounds
        ref = look_reference(
            [FrameMeasures(seam=np.stack(self.seam_b), sharpness=np.full(len(morphed), np.nan))]
        )
        sc = np.stack(self.seam_c)
        part = {}
        for label, sel in (("morphed", morphed), ("recorded", ~morphed), ("recorded_near", near)):
            if sel.any():
                m = FrameMeasures(seam=sc[sel], sharpness=np.full(int(sel.sum()), np.nan))
                part[label] = round(summarise([m], ref).seam_excess, 3)
        if "morphed" in part:
            out["seam_excess"] = {**part, "ratio": _ratio(part["morphed"], part["recorded"]),
                                  "ratio_near": _ratio(part["morphed"], part.get("recorded_near", np.nan))}  # fmt: skip
        out["accept_morphed_no_worse"] = {k: bool(out[k]["ratio"] <= 1.0) for k in (*keys, "seam_excess")
                                          if k in out}  # fmt: skip
        return out

    def sheet(self, path: Path, columns: int = 4) -> None:
        if not self.tiles:
            return
        tiles = []
        for img, label in self.tiles:
            t = img.copy()
            cv2.putText(t, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1)
            tiles.append(t)
        while len(tiles) % columns:
            tiles.append(np.zeros_like(tiles[0]))
        rows = [np.hstack(tiles[r : r + columns]) for r in range(0, len(tiles), columns)]
        cv2.imwrite(str(path), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))


def seams(item: str, sheets: Path | None, repeat: int = 1) -> dict:
    name, speaker = open_named(item)
    synth = Synthesizer(speaker, head_motion="flexible")
    if synth.track is None:
        return {"flexible": False, "note": "no speaking head-motion patterns: flexible fell back to repeated"}
    probe = SeamProbe(synth)
    t0 = time.perf_counter()
    joins: list = []
    n = 0
    for plan in synth.stream_text(" ".join([TEXT] * repeat)):
        part: list = []
        for _frame in synth.frames(plan, start=n, joins=part):
            n += 1
        joins += part
    row = probe.report()
    row["joins"] = len(joins)
    row["join_lce_px"] = round(float(np.mean([q.lce for q in joins])), 3) if joins else None
    row["join_psnr_db"] = round(float(np.mean([q.psnr for q in joins])), 2) if joins else None
    row["seconds"] = round(time.perf_counter() - t0, 1)
    if sheets is not None:
        probe.sheet(sheets / f"{name}_morphs.png")
        row["sheet"] = str(sheets / f"{name}_morphs.png")
    return row


def say_once(speaker: str, head_motion: str, out: Path) -> tuple[float, float, bool]:
    """``(wall_s, audio_s, fell_back)`` of one CLI ``say`` of :data:`TEXT`."""
    cmd = [sys.executable, "-m", "talkinghead.cli", "say", TEXT, "--speaker", speaker, "-o", str(out),
           "--head-motion", head_motion]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(proc.stderr)
    import av

    with av.open(str(out)) as c:
        audio = next(s for s in c.streams if s.type == "audio")
        duration = float(audio.duration * audio.time_base)
    return wall, duration, "no speaking head-motion patterns" in proc.stderr


def speed(speaker: str, runs: int) -> dict:
    walls: dict[str, list[float]] = {"flexible": [], "repeated": []}
    audio = 0.0
    fell_back = False
    with tempfile.TemporaryDirectory() as d:
        for k in range(runs):
            for mode in ("flexible", "repeated") if k % 2 == 0 else ("repeated", "flexible"):
                print(f"speed: {mode} run {k + 1}", file=sys.stderr)
                wall, audio, fb = say_once(speaker, mode, Path(d) / f"{mode}.mp4")
                walls[mode].append(wall)
                fell_back |= fb and mode == "flexible"
    out: dict = {
        "speaker": speaker,
        "audio_s": round(audio, 2),
        "runs": runs,
        "flexible_fell_back": fell_back,
    }
    for mode, w in walls.items():
        out[mode] = {"wall_s": [round(x, 2) for x in w], "wall_per_audio": [round(x / audio, 3) for x in w],
                     "median_wall_per_audio": round(float(np.median(w)) / audio, 3)}  # fmt: skip
    out["flexible_over_repeated"] = round(
        float(np.median(walls["flexible"]) / np.median(walls["repeated"])), 3
    )
    out["accept_flexible_within_0.5"] = out["flexible"]["median_wall_per_audio"] <= 0.5
    return out


def _pose_step(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Rotation (°, norm of the Euler angles' change) and translation change between raw poses."""
    return float(np.degrees(np.linalg.norm(b[:3] - a[:3]))), float(np.linalg.norm(b[3:] - a[3:]))


def idle(item: str, n: int) -> dict:
    _, speaker = open_named(item)
    synth = Synthesizer(speaker, head_motion="flexible")
    if synth.track is None:
        return {"flexible": False, "note": "no head-motion patterns: no resting frames"}
    track = synth.track
    backdrops: list = []
    orig_resting = track.resting

    def resting(frames: int):
        b = orig_resting(frames)
        backdrops.append(b)
        return b

    track.resting = resting  # type: ignore[method-assign]
    runs, frames = [], []
    for _ in range(2):
        t0 = time.perf_counter()
        frames = list(synth.resting_frames(n))
        runs.append(len(frames) / (time.perf_counter() - t0))
    last, rest = frames[-1], backdrops[-1]
    grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.float32) for f in frames]
    pixel_steps = np.array([np.abs(b - a).mean() for a, b in itertools.pairwise(grey)])
    pose_steps = np.array([_pose_step(a, b) for a, b in itertools.pairwise(rest.poses)])
    # the next plan: its first rendered frame, and the background frame it was pasted on
    first_bg: list[np.ndarray] = []
    orig_render = synth.renderer.render_frame

    def render(j, rgb, alpha, *, background=None, out=None):
        if background is not None and not first_bg:
            first_bg.append(background.frames[j].copy())
        return orig_render(j, rgb, alpha, background=background, out=out)

    synth.renderer.render_frame = render  # type: ignore[method-assign]
    plan = next(iter(synth.stream_text(NEXT_TEXT)))
    first = next(iter(synth.frames(plan, start=0)))
    g_last = cv2.cvtColor(last, cv2.COLOR_RGB2GRAY).astype(np.float32)
    to_first = float(np.abs(cv2.cvtColor(first, cv2.COLOR_RGB2GRAY).astype(np.float32) - g_last).mean())
    to_first_bg = float(
        np.abs(cv2.cvtColor(first_bg[0], cv2.COLOR_RGB2GRAY).astype(np.float32) - g_last).mean()
    )
    rot, trans = _pose_step(rest.poses[-1], plan.backdrop.poses[0])

    def spread(v: np.ndarray) -> dict[str, float]:
        return {"median": round(float(np.median(v)), 3), "p95": round(float(np.percentile(v, 95)), 3),
                "max": round(float(v.max()), 3)}  # fmt: skip

    out = {
        "frames": n,
        "frames_per_s": [round(x, 1) for x in runs],
        "accept_at_least_50": bool(min(runs) >= 50),
        "resting_windows": list(rest.tags),
        "resting_joins": sum(j is not None for j in rest.joins),
        "consecutive_pixel_step": spread(pixel_steps),
        "consecutive_rotation_deg": spread(pose_steps[:, 0]),
        "consecutive_translation": spread(pose_steps[:, 1]),
        "to_next_plan": {
            "pixel_step_rendered": round(to_first, 3),
            "pixel_step_background": round(to_first_bg, 3),
            "rotation_deg": round(rot, 3),
            "translation": round(trans, 3),
            "next_plan_first_is_join": plan.backdrop.joins[0] is not None,
        },
    }
    if min(runs) < 50:
        out["profile_ms_per_frame"] = profile_resting(synth, n)
    return out


def profile_resting(synth: Synthesizer, n: int, top: int = 14) -> list[dict]:
    """cProfile of one more ``resting_frames(n)``: the functions with the most cumulative time, in ms
    per resting frame."""
    prof = cProfile.Profile()
    prof.enable()
    for _ in synth.resting_frames(n):
        pass
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    rows = []
    for (file, line, func), (_cc, calls, tt, ct, _) in stats.stats.items():  # type: ignore[attr-defined]
        rows.append({"function": f"{Path(file).name}:{line}({func})", "calls": calls,
                     "cum_ms_per_frame": round(ct / n * 1000, 2), "own_ms_per_frame": round(tt / n * 1000, 2)})  # fmt: skip
    rows.sort(key=lambda r: -r["cum_ms_per_frame"])
    return rows[:top]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("speakers", nargs="*", help="NAME=DIR speaker databases for the seams, or 'default'")
    ap.add_argument("--speed-speaker", help="the database `say` is timed on (GRID s1)")
    ap.add_argument("--repeat", type=int, default=3, help="the seams' text spoken this many times over")
    ap.add_argument("--runs", type=int, default=3, help="runs of each head motion, alternating")
    ap.add_argument(
        "--idle", nargs="*", default=[], help="NAME=DIR databases (or 'default') of the idle figures"
    )
    ap.add_argument("--idle-frames", type=int, default=250)
    ap.add_argument("--sheets", help="folder for the contact sheets of morphed frames")
    args = ap.parse_args()
    sheets = Path(args.sheets) if args.sheets else None
    if sheets is not None:
        sheets.mkdir(parents=True, exist_ok=True)
    report: dict = {"benchmark": "head_motion_render", "text": TEXT, "seams": {}, "idle": {}}
    for item in args.speakers:
        print(f"seams: {item}", file=sys.stderr)
        report["seams"][item.partition("=")[0]] = seams(item, sheets, args.repeat)
    if args.speed_speaker:
        report["speed"] = speed(args.speed_speaker, args.runs)
    for item in args.idle:
        print(f"idle: {item}", file=sys.stderr)
        report["idle"][item.partition("=")[0]] = idle(item, args.idle_frames)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
