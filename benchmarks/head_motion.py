"""Head motion as rendered (issue 20's acceptance figures): smoothness at the transitions, and the flow's
quality there.

One ~30 s text in the style of the thesis' sec. 5.2.2 (``<prosody motion="medium">`` and ``"strong"``
spans, untagged speech and a ``<head_motion_break/>``: the tags both databases' scene has; nod and shake
are VidTIMIT's only) is rendered with ``talkinghead say --transition-alpha hermite`` and ``linear`` on the
built-in default speaker and on VidTIMIT fadg0 (``--vidtimit``), each with ``--timeline`` (``say`` has no
random choice: the two schedules select the same windows, which the JSON checks).

1. Smoothness. The head pose of every frame of the RENDERED video is estimated again as the build
   estimates it (:class:`~talkinghead.vision.landmarks.LandmarkDetector` landmarks, then
   :func:`~talkinghead.vision.pose.estimate_poses` against the database's 3D mask, with its default
   zero-lag smoothing), put into motion units with the database's median distance
   (:func:`~talkinghead.vision.motion.pose_units`, as ``load_patterns`` does), and differenced: speed
   ``v(i) = (p(i+1) − p(i))·fps`` and its change ``|Δv|(i) = ‖v(i) − v(i−1)‖`` (deg/s per frame for the
   rotation, hundredths of the distance per second per frame for the translation, separately). Per
   transition of the timeline the maximum of ``|Δv|`` over its frames ``first_frame − 1 … first_frame +
   frames`` (``per_transition``: with its ``lead``, the frames it begins before its window, and the
   same maxima of the planned poses, ``planned_max_dv``); the reference is the 95th percentile of ``|Δv|`` inside the database's recorded patterns,
   from its STORED poses: the build measured them with the same tracker and estimator on the recorded
   frames (``reference: stored``). A second reference, measured on the rendered video itself (its
   frames inside windows, at least 3 frames from any transition and the ends: recorded motion through
   the very same pipeline, re-encoding and pasted mouth included), is given as ``rendered_windows_p95``.
   The estimator's zero-lag smoothing (which the stored poses went through too) may soften an impulse:
   ``unsmoothed_poses`` gives the transition maxima and the in-video reference of the same landmarks
   with ``smoothness=0``. ``recorded_spans_at_or_below_p95``: how often the recorded motion itself
   passes the test, the share of the stored patterns' stretches as long as a transition's range with
   both maxima ≤ the p95 (mean over the transitions): the rate a join moving like recorded motion
   would pass at. ``planned_poses``: the same figures of the poses the plan pastes at (no video
   involved: what the schedule itself gives); ``alpha_seen_error_mean``: how far the re-estimated pose
   of the morphed frames is from the ``α`` they were morphed at (its advance along the step);
   ``planned_through_estimator``: the planned poses plus the tracker's own noise in this video (its
   unsmoothed minus smoothed poses), smoothed as the estimator smooths: whether the estimator could
   show the plan's difference between the schedules at all.
2. Flow. Mean LCE (px) and PSNR (dB) of the transitions as the renderer measured them on the face box
   (the timeline), beside the thesis' 6.7 px and 29 dB; and the PSNR on that box recomputed here with the
   region the pasted mouth may cover left out (``psnr_db_without_paste_region``: the renderer's pasting
   region at the second frame's pose; the flow is measured on the recorded frames, whose own mouth the
   pasted one replaces).

Prints one JSON object (about 3 minutes with the default speaker cached). ``--text-file`` renders
another tagged text instead: settings are chosen on the texts of ``benchmarks/head_motion_texts/``
(other sentences, the same tags) and reported on the built-in text. One text's joins are few and the
tracker's reading of each is noisy (a one-frame slip at a pasted mouth, a bump inside a morph), so a
change is judged on all of them. ``--schedules hermite`` renders the Hermite schedule alone.

    TALKINGHEAD_CACHE=/tmp/wtA-cache PYTHONPATH=src .venv/bin/python benchmarks/head_motion.py \\
        --vidtimit /tmp/i18/db_fadg0_prior --work /tmp/hm20 [--sheets /tmp/hm20/sheets]

(a cache of its own: the shared one holds the default speaker of one version of the code at a time, and
both schedules must be rendered on the same database).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.synthesis.headmotion import load_patterns
from talkinghead.synthesis.render import Renderer, load_background
from talkinghead.synthesis.transition import optical_flow, psnr, warped_onto
from talkinghead.vision.landmarks import LandmarkDetector
from talkinghead.vision.motion import pose_units
from talkinghead.vision.pose import estimate_poses, rts_smooth
from talkinghead.vision.video import probe, read_frames

TEXT = (
    'Are you ok? <prosody motion="medium">I hope so.</prosody> <prosody motion="strong">Are you happy?</prosody> '
    '<prosody motion="medium">I hope so.</prosody> In Northern Ireland, lessons in personal finance are compulsory '
    "for all children, and there are calls for it to be extended across the UK. <head_motion_break/> "
    '<prosody motion="strong">The governor of the Bank of England has blamed financial firms and policy makers '
    'for the economic crisis, admitting that we let it slip.</prosody> <prosody motion="medium">Oil prices fall '
    "for the third day in a row, as a government report suggested that demand remains sluggish.</prosody> "
    '<prosody motion="strong">Falling in love comes at the cost of losing two close friends, a study says.</prosody>'
)
SCHEDULES = ("hermite", "linear")
THESIS = {"lce_px": 6.7, "psnr_db": 29.0}
MARGIN = 3
"""Frames between a transition (or an end of the video) and the window frames of the in-video reference."""


def render(speaker: str | None, schedule: str, work: Path, name: str, reuse: bool, words: str) -> tuple[Path, dict]:
    """``say`` the text ``words``; the video and its timeline."""
    video, timeline = work / f"{name}_{schedule}.mp4", work / f"{name}_{schedule}.json"
    if not (reuse and video.exists() and timeline.exists()):
        text = work / "text.txt"
        text.write_text(words + "\n", encoding="utf-8")
        cmd = [str(Path(sys.executable).with_name("talkinghead")), "say", "--text-file", str(text), "-o", str(video),
               "--timeline", str(timeline), "--transition-alpha", schedule]  # fmt: skip
        if speaker is not None:
            cmd += ["--speaker", speaker]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return video, json.loads(timeline.read_text(encoding="utf-8"))


def distance_of(speaker: Speaker) -> float:
    """The median ``tz`` of the database's valid background frames (as ``load_patterns`` takes it)."""
    seen = [poses[ok] for poses, ok, _ in speaker.background_rows().values() if ok.any()]
    return float(np.median(np.vstack(seen)[:, 5]))


def speed_change(units: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """``|Δv|`` per frame ``(F,)`` of rotation and of translation (NaN at the ends and next to frames
    without a pose)."""
    v = np.diff(units, axis=0) * fps
    dv = np.full((len(units), 6), np.nan)
    dv[1:-1] = np.diff(v, axis=0)
    return np.linalg.norm(dv[:, :3], axis=1), np.linalg.norm(dv[:, 3:], axis=1)


def retrack(video: Path, speaker: Speaker) -> tuple[np.ndarray, np.ndarray, tuple[slice, slice]]:
    """``(F, 6)`` poses of every frame of ``video`` estimated as the build does (NaN without a face), the
    same without the estimator's smoothing, and the box around the face landmarks of all frames."""
    info = probe(video)
    with LandmarkDetector() as detector:
        track = detector.track(read_frames(video))
    size = (info.width, info.height)
    out = []
    for smoothness in (2.0, 0.0):  # 2: estimate_poses' default, the build's
        poses = estimate_poses(track, speaker.mask(), size, smoothness=smoothness)
        out.append(np.where(poses.valid[:, None], poses.vector, np.nan))
    xy = track.points[track.valid][..., :2].reshape(-1, 2)
    (x0, y0), (x1, y1) = np.nanpercentile(xy, 1, axis=0), np.nanpercentile(xy, 99, axis=0)
    m = 0.15 * max(x1 - x0, y1 - y0)
    box = slice(max(0, int(y0 - m)), int(y1 + m)), slice(max(0, int(x0 - m)), int(x1 + m))
    return out[0], out[1], box


def planned_poses(speaker: Speaker, timeline: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(F, 6)`` the poses the plan gives each output frame (a window's recorded pose; in a transition
    ``a + α·(b − a)`` of its two recorded frames, as the backdrop pastes at) and ``(F,)`` its ``α`` (NaN
    outside transitions)."""
    rows = speaker.background_rows()
    out = np.full((len(timeline["frames"]), 6), np.nan)
    alpha = np.full(len(out), np.nan)
    for i, f in enumerate(timeline["frames"]):
        bg = f["background"]
        if "transition" in bg:
            bu, brow, au, arow = bg["transition"]
            a, b = rows[bu][0][brow], rows[au][0][arow]
            out[i] = a + bg["alpha"] * (b - a)
            alpha[i] = bg["alpha"]
        else:
            out[i] = rows[bg["utterance"]][0][bg["background_frame"]]
    return out, alpha


def followed_alpha(poses: np.ndarray, alpha: np.ndarray, timeline: dict) -> float:
    """Mean ``|α_seen − α|`` over the morphed frames: ``α_seen`` the re-estimated pose's advance from the
    frame before the transition to the frame after it (projected on that step; rotation and translation
    in motion units together)."""
    err = []
    for tr in timeline["head_motion"]["transitions"]:
        a, b = tr["first_frame"] - 1, tr["first_frame"] + tr["frames"]
        step = poses[b] - poses[a]
        if not np.isfinite(step).all() or np.linalg.norm(step) < 1e-6:
            continue
        seen = (poses[a + 1 : b] - poses[a]) @ step / float(step @ step)
        err += list(np.abs(seen - alpha[a + 1 : b]))
    return _r(np.nanmean(err)) if err else None


def pattern_reference(speaker: Speaker) -> dict[str, Any]:
    """``|Δv|`` inside the stored patterns: p95 (and p50, max) of rotation and translation."""
    rot, trans = [], []
    for p in load_patterns(speaker):
        r, t = speed_change(p.pose, speaker.fps)
        rot.append(r[1:-1])
        trans.append(t[1:-1])
    r, t = np.concatenate(rot), np.concatenate(trans)
    return {"reference": "stored", "frames": len(r), **_quantiles(r, t)}


def recorded_span_share(speaker: Speaker, timeline: dict, ref: dict) -> float | None:
    """How often the recorded motion itself passes the transitions' test: per transition, the share of
    the stretches of the stored patterns as long as its range (``frames + 2``) whose largest ``|Δv|``
    of rotation and of translation are both ≤ the p95; the mean over the transitions."""
    p95 = np.array([ref["rotation_deg_s"]["p95"], ref["translation_s"]["p95"]])
    series = [np.stack(speed_change(p.pose, speaker.fps))[:, 1:-1] for p in load_patterns(speaker)]
    shares = []
    for tr in timeline["head_motion"]["transitions"]:
        n = tr["frames"] + 2
        ok = [(np.lib.stride_tricks.sliding_window_view(s, n, axis=1).max(axis=2) <= p95[:, None]).all(axis=0)
              for s in series if s.shape[1] >= n]  # fmt: skip
        if ok:
            shares.append(float(np.concatenate(ok).mean()))
    return _r(np.mean(shares)) if shares else None


def _quantiles(r: np.ndarray, t: np.ndarray) -> dict[str, Any]:
    r, t = r[np.isfinite(r)], t[np.isfinite(t)]
    return {"rotation_deg_s": {"p50": _r(np.percentile(r, 50)), "p95": _r(np.percentile(r, 95)), "max": _r(r.max())},
            "translation_s": {"p50": _r(np.percentile(t, 50)), "p95": _r(np.percentile(t, 95)), "max": _r(t.max())}}  # fmt: skip


def _r(x: float, n: int = 3) -> float | None:
    return round(float(x), n) if np.isfinite(x) else None


def smoothness(poses: np.ndarray, timeline: dict, distance: float, fps: float, ref: dict) -> dict[str, Any]:
    """The transitions' maximum ``|Δv|`` against the reference p95, and the in-video reference."""
    rot, trans = speed_change(pose_units(poses, distance), fps)
    p95r, p95t = ref["rotation_deg_s"]["p95"], ref["translation_s"]["p95"]
    near = np.zeros(len(rot), bool)
    near[:MARGIN] = near[-MARGIN:] = True
    rows, mr, mt = [], [], []
    for tr in timeline["head_motion"]["transitions"]:
        a, b = tr["first_frame"] - 1, tr["first_frame"] + tr["frames"]
        near[max(0, a - MARGIN) : b + MARGIN + 1] = True
        r, t = np.nanmax(rot[a : b + 1]), np.nanmax(trans[a : b + 1])
        mr.append(r)
        mt.append(t)
        rows.append({"first_frame": tr["first_frame"], "frames": tr["frames"], "lead": tr.get("lead", 0),
                     "pose_step": tr["pose_step"],
                     "max_dv_rotation": _r(r, 2), "max_dv_translation": _r(t, 2),
                     "ok": bool(r <= p95r and t <= p95t)})  # fmt: skip
    mr_, mt_ = np.array(mr), np.array(mt)
    inside = _quantiles(rot[~near], trans[~near])
    return {
        "transitions": len(rows),
        "share_at_or_below_p95": {"rotation": _r(np.mean(mr_ <= p95r)), "translation": _r(np.mean(mt_ <= p95t)),
                                  "both": _r(np.mean((mr_ <= p95r) & (mt_ <= p95t)))},
        "share_at_or_below_rendered_windows_p95": {
            "rotation": _r(np.mean(mr_ <= inside["rotation_deg_s"]["p95"])),
            "translation": _r(np.mean(mt_ <= inside["translation_s"]["p95"]))},
        "transition_max_rotation_deg_s": {"median": _r(np.median(mr_)), "max": _r(mr_.max())},
        "transition_max_translation_s": {"median": _r(np.median(mt_)), "max": _r(mt_.max())},
        "rendered_windows_p95": {"frames": int((~near).sum()), **inside},
        "frames_without_face": int(np.isnan(poses[:, 0]).sum()),
        "per_transition": rows,
    }  # fmt: skip


def flow_quality(speaker: Speaker, timeline: dict) -> dict[str, Any]:
    """The timeline's LCE and PSNR, and the PSNR recomputed without the pasting region."""
    trs = timeline["head_motion"]["transitions"]
    out: dict[str, Any] = {
        "transitions": len(trs),
        "lce_px_mean": _r(np.mean([t["lce_px"] for t in trs])),
        "psnr_db_mean": _r(np.mean([t["psnr_db"] for t in trs]), 2),
        "thesis": THESIS,
    }
    renderer = Renderer(speaker)
    again, without = [], []
    frames = timeline["frames"]
    for t in trs:
        bu, brow, au, arow = frames[t["first_frame"]]["background"]["transition"]
        a, b = load_background(speaker, bu, brow, 1), load_background(speaker, au, arow, 1)
        fa, fb = a.frames[0], b.frames[0]
        backward = optical_flow(fb, fa)
        box = renderer.region(0, b)
        if box is None:
            continue
        rows, cols = box
        rows = slice(max(0, 2 * rows.start - rows.stop), rows.stop)  # raised by its height, as the pipeline
        face = np.zeros(fb.shape[:2], bool)
        face[rows, cols] = True
        paste = renderer.frame_alpha(0, np.full(renderer.paste_alpha.shape, 255, np.uint8), b) > 0
        warped = warped_onto(fb, fa, backward)
        again.append(psnr(warped, fb, face))
        without.append(psnr(warped, fb, face & ~paste))
        renderer.forget(b)
    out["psnr_db_recomputed_mean"] = _r(np.mean(again), 2)
    out["psnr_db_without_paste_region_mean"] = _r(np.mean(without), 2)
    out["psnr_db_without_paste_region"] = [_r(x, 2) for x in without]
    return out


def contact_sheet(video: Path, timeline: dict, box: tuple[slice, slice], path: Path, count: int = 5) -> None:
    """Rows of the face (``box``) in frames ``first_frame − 2 … first_frame + frames + 1`` of the first
    ``count`` transitions."""
    trs = timeline["head_motion"]["transitions"][:count]
    want = {i for t in trs for i in range(t["first_frame"] - 2, t["first_frame"] + t["frames"] + 2)}
    got = {i: f[box] for i, f in enumerate(read_frames(video)) if i in want}
    rows = []
    width = max(t["frames"] for t in trs) + 4
    for t in trs:
        row = [got[i] for i in range(t["first_frame"] - 2, t["first_frame"] + t["frames"] + 2) if i in got]
        rows.append(np.hstack(row + [np.zeros_like(row[0])] * (width - len(row))))
    sheet = np.vstack(rows)
    scale = min(1.0, 2400 / sheet.shape[1])
    sheet = cv2.resize(sheet, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vidtimit", default="/tmp/i18/db_fadg0_prior", help="VidTIMIT fadg0 database")
    ap.add_argument("--work", default="/tmp/hm20", help="folder for the rendered videos and timelines")
    ap.add_argument("--reuse", action="store_true", help="keep videos already rendered into --work")
    ap.add_argument("--sheets", help="write PNG contact sheets of the first transitions into this folder")
    ap.add_argument("--text-file", help="another tagged text than the built-in one (to choose settings on)")
    ap.add_argument("--schedules", default=",".join(SCHEDULES), help="α schedules to render (default: both)")
    args = ap.parse_args()
    words = TEXT if args.text_file is None else Path(args.text_file).read_text(encoding="utf-8").strip()
    schedules = tuple(args.schedules.split(","))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    out: dict[str, Any] = {"benchmark": "head_motion", "text_words": len(words.split()), "text_file": args.text_file}
    for name, db in (("default", None), ("vidtimit", args.vidtimit)):
        if db is None:
            from talkinghead.studio.default import open_default_speaker

            speaker = open_default_speaker()
        else:
            speaker = open_speaker(db)
        distance = distance_of(speaker)
        ref = pattern_reference(speaker)
        res: dict[str, Any] = {"path": str(speaker.path), "fps": speaker.fps, "distance": _r(distance, 2),
                               "patterns_dv": ref}  # fmt: skip
        windows = {}
        for schedule in schedules:
            t0 = time.perf_counter()
            video, timeline = render(db, schedule, work, name, args.reuse, words)
            t1 = time.perf_counter()
            poses, raw, box = retrack(video, speaker)
            t2 = time.perf_counter()
            windows[schedule] = timeline["head_motion"]["windows"]
            res[schedule] = {"frames": len(timeline["frames"]), "windows": len(windows[schedule]),
                             "render_s": round(t1 - t0, 1), "retrack_s": round(t2 - t1, 1),
                             **smoothness(poses, timeline, distance, speaker.fps, ref)}  # fmt: skip
            plan, alpha = planned_poses(speaker, timeline)
            planned = smoothness(plan, timeline, distance, speaker.fps, ref)
            res[schedule]["planned_poses"] = {k: planned[k] for k in (
                "share_at_or_below_p95", "transition_max_rotation_deg_s", "transition_max_translation_s")}  # fmt: skip
            res[schedule]["recorded_spans_at_or_below_p95"] = recorded_span_share(speaker, timeline, ref)
            for row, p in zip(res[schedule]["per_transition"], planned["per_transition"], strict=True):
                row["planned_max_dv"] = [p["max_dv_rotation"], p["max_dv_translation"]]
            n = min(len(plan), len(raw))
            noise = np.nan_to_num(raw[:n] - poses[:n])  # frames without a face: the plan alone
            through = rts_smooth(plan[:n] + noise, 2.0)  # the plan with the tracker's noise, smoothed
            through_fig = smoothness(through, timeline, distance, speaker.fps, ref)
            res[schedule]["planned_through_estimator"] = {k: through_fig[k] for k in (
                "share_at_or_below_p95", "transition_max_rotation_deg_s", "transition_max_translation_s")}  # fmt: skip
            res[schedule]["alpha_seen_error_mean"] = followed_alpha(
                pose_units(poses, distance), alpha, timeline
            )
            unsmoothed = smoothness(raw, timeline, distance, speaker.fps, ref)
            res[schedule]["unsmoothed_poses"] = {k: unsmoothed[k] for k in (
                "share_at_or_below_rendered_windows_p95", "transition_max_rotation_deg_s",
                "transition_max_translation_s", "rendered_windows_p95")}  # fmt: skip
            if schedule == "hermite":
                res["flow"] = flow_quality(speaker, timeline)
            if args.sheets:
                Path(args.sheets).mkdir(parents=True, exist_ok=True)
                contact_sheet(video, timeline, box, Path(args.sheets) / f"{name}_{schedule}.png")
        if len(windows) > 1:
            res["same_windows"] = len({json.dumps(w) for w in windows.values()}) == 1
        out[name] = res
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
