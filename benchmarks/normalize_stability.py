"""Stability of the lower-face normalization (landmarks → pose → normalized view) on real clips.

Over all frames of a set of clips of one speaker, the mask is built from the clips' landmarks,
poses are estimated, and frame landmarks are mapped into normalized-view coordinates
(``Normalizer.to_view``). A perfect normalization keeps points that do not move with speech at one
view position, so their spread is the error:

* ``rigid_std_px``: per-clip spread (std, view pixels) of the nose base (the rigid point of the lower
  face) and of the other rigid lower-face points (the alar bases of the nostrils), per axis and radial
  (``r`` = sqrt(std_x² + std_y²)), the RMS over clips; ``pooled`` = the spread over all clips at once.
* ``mouth_corners_closed``: the same for the mouth corners in frames with closed lips (inner-lip gap
  < 1 % of the eye-corner distance), and their distance in the view (the view's scale:
  ``ViewSpec.mouth_width`` is 60 px by default).
* ``image_jitter_px``: a landmark-free check: the RMS frame-to-frame shift (ECC alignment) of the
  nose (nostrils, nose base) in a taller view of the same scale, i.e. visible jitter of the
  normalization. Unlike the landmark spreads it does not reward poses that follow the landmarks'
  own noise.
* ``by_yaw``, ``by_pitch``: per |yaw| (|pitch|) range, the RMS distance of the nose base (all
  frames) and of the mouth corners (closed lips) from their frontal median, and the image jitter
  (what matters on head-turn clips such as VidTIMIT ``head*.mp4``; pooled over clips, so it includes
  any clip-to-clip offset). A landmark hidden at that pose (the nose base behind the nose tip when
  the head bows, the far mouth corner behind the cheek beyond ~45° of yaw) maps to what the view
  shows at its pixel, so these ranges mix occlusion with normalization error.
* ``ms_per_frame``: decode, landmarks, pose (whole track incl. smoothing, per frame), normalize.

    .venv/bin/python benchmarks/normalize_stability.py [--data DIR] [--clips N] [--glob PATTERN]
        [--method procrustes|pnp] [--smoothness S]

Defaults: the first 20 clips of ../shared/data/grid_s1/train. For the VidTIMIT head-rotation
sequences: ``--data ../shared/data/vidtimit_fadg0 --glob 'head*.mp4'``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from talkinghead.vision.landmarks import (
    MOUTH_CORNERS,
    NOSE_BASE,
    NOSTRILS,
    FaceTrack,
    LandmarkDetector,
    closed_mouth,
)
from talkinghead.vision.mask import build_mask
from talkinghead.vision.normalize import Normalizer, ViewSpec
from talkinghead.vision.pose import Poses, estimate_poses
from talkinghead.vision.video import probe, read_frames

RIGID_LOWER = {"nose_base": NOSE_BASE, "nostril_left": int(NOSTRILS[0]), "nostril_right": int(NOSTRILS[1])}
"""Rigid points of the lower face: the base of the columella and the alar bases."""


def view_points(nz: Normalizer, track: FaceTrack, poses: Poses, idx: np.ndarray) -> np.ndarray:
    """(N, len(idx), 2) view coordinates of landmarks ``idx`` (NaN where there is no pose)."""
    out = np.full((len(track), len(idx), 2), np.nan)
    for i in np.flatnonzero(poses.valid):
        out[i] = nz.to_view(track.points[i, idx, :2], poses[i])
    return out


def spread(clips: list[np.ndarray]) -> dict:
    """Per-clip std (x, y, radial) of (N, 2) point tracks, RMS over clips, and pooled."""
    per = []
    for p in clips:
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) >= 2:
            per.append(p.std(axis=0))
    if not per:
        return {"x": None, "y": None, "r": None, "pooled_r": None}
    s = np.sqrt(np.mean(np.square(per), axis=0))
    allp = np.concatenate([p[np.isfinite(p).all(axis=1)] for p in clips])
    pooled = allp.std(axis=0)
    return {
        "x": round(float(s[0]), 3),
        "y": round(float(s[1]), 3),
        "r": round(float(np.hypot(*s)), 3),
        "pooled_r": round(float(np.hypot(*pooled)), 3),
    }


def nose_patch(mask_view: Normalizer) -> tuple[slice, slice]:
    """Rows and columns of the nose (mid-bridge to just below the nose base, nostril to nostril)
    in a view: rigid and textured, so image alignment between frames is well posed there."""
    uv = mask_view.mask_to_view(mask_view.mask.points[[5, NOSE_BASE, *NOSTRILS]])
    y0, y1 = round(uv[0, 1]), round(uv[1, 1]) + 4
    x0, x1 = round(uv[2, 0]) - 6, round(uv[3, 0]) + 6
    h, w = mask_view.spec.height, mask_view.spec.width
    return slice(max(y0, 0), min(y1, h)), slice(max(x0, 0), min(x1, w))


def patch_jitter(images: list[np.ndarray], patch: tuple[slice, slice]) -> list[float]:
    """Frame-to-frame shifts (px) of ``patch`` between consecutive views: the translation that best
    aligns them (ECC, sub-pixel, insensitive to brightness changes)."""
    band = [
        cv2.cvtColor(np.ascontiguousarray(im[patch]), cv2.COLOR_RGB2GRAY).astype(np.float32) for im in images
    ]
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    out = []
    for a, b in itertools.pairwise(band):
        try:
            _, warp = cv2.findTransformECC(
                a, b, np.eye(2, 3, dtype=np.float32), cv2.MOTION_TRANSLATION, crit, None, 3
            )
        except cv2.error:  # no texture to align
            out.append(np.nan)
            continue
        out.append(float(np.hypot(warp[0, 2], warp[1, 2])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared/data/grid_s1/train"))
    ap.add_argument("--clips", type=int, default=20)
    ap.add_argument("--glob", default=None, help="file pattern in --data (default: *.mpg, else *.mp4)")
    ap.add_argument("--method", default="weak-pnp", choices=["weak-pnp", "procrustes", "pnp"])
    ap.add_argument("--smoothness", type=float, default=None, help="pose smoothing (default: the library's)")
    args = ap.parse_args()
    data = Path(args.data)
    pattern = args.glob or ("*.mpg" if any(data.glob("*.mpg")) else "*.mp4")
    files = sorted(data.glob(pattern))[: args.clips]
    if not files:
        sys.exit(f"no {pattern} files in {data}")

    t_decode = t_lm = t_pose = t_norm = 0.0
    n_frames = 0
    tracks: list[FaceTrack] = []
    infos = []
    with LandmarkDetector() as det:
        for f in files:
            infos.append(probe(f))
            det.reset()
            pts, valid, faces = [], [], []
            it = read_frames(f)
            while True:
                t0 = time.perf_counter()
                frame = next(it, None)
                t1 = time.perf_counter()
                if frame is None:
                    break
                p, n = det.detect(frame)
                t2 = time.perf_counter()
                t_decode += t1 - t0
                t_lm += t2 - t1
                pts.append(np.full((478, 3), np.nan, np.float32) if p is None else p)
                valid.append(p is not None)
                faces.append(n)
            tracks.append(FaceTrack(np.stack(pts), np.array(valid), np.array(faces, np.int8)))
            n_frames += len(pts)

    t0 = time.perf_counter()
    mask = build_mask(tracks)
    t_mask = time.perf_counter() - t0
    nz = Normalizer(mask)
    kw = {} if args.smoothness is None else {"smoothness": args.smoothness}
    poses = []
    for tr, info in zip(tracks, infos, strict=True):
        t0 = time.perf_counter()
        poses.append(estimate_poses(tr, mask, (info.width, info.height), method=args.method, **kw))
        t_pose += time.perf_counter() - t0

    diag = Normalizer(mask, ViewSpec(nz.spec.width, 2 * nz.spec.height, nz.spec.mouth_width))
    patch = nose_patch(diag)
    jitter: list[np.ndarray] = []
    pair_yaw: list[np.ndarray] = []
    pair_pitch_list: list[np.ndarray] = []
    for f, ps in zip(files, poses, strict=True):
        images, kept = [], []
        for i, frame in enumerate(read_frames(f)):
            if i >= len(ps) or not ps.valid[i]:
                continue
            pose = ps[i]
            t0 = time.perf_counter()
            nz.normalize(frame, pose)
            t_norm += time.perf_counter() - t0
            images.append(diag.normalize(frame, pose)[0])
            kept.append(i)
        if len(kept) < 2:
            continue
        k = np.array(kept)
        consecutive = np.diff(k) == 1
        yaw = np.abs(ps.rotation[k, 1])
        jitter.append(np.array(patch_jitter(images, patch))[consecutive])
        pair_yaw.append(np.rad2deg(np.maximum(yaw[1:], yaw[:-1]))[consecutive])
        pitch = np.abs(ps.rotation[k, 0])
        pair_pitch_list.append(np.rad2deg(np.maximum(pitch[1:], pitch[:-1]))[consecutive])
    jit = np.concatenate(jitter) if jitter else np.zeros(0)
    jit_yaw = np.concatenate(pair_yaw) if pair_yaw else np.zeros(0)

    rigid_idx = np.array(list(RIGID_LOWER.values()))
    rigid_view = [view_points(nz, tr, ps, rigid_idx) for tr, ps in zip(tracks, poses, strict=True)]
    corners_view = []
    widths = []
    for tr, ps in zip(tracks, poses, strict=True):
        closed = closed_mouth(tr.points) & ps.valid
        v = view_points(nz, tr[closed], ps.take(closed), MOUTH_CORNERS)
        corners_view.append(v)
        widths.append(np.linalg.norm(v[:, 1] - v[:, 0], axis=1))
    w_all = np.concatenate(widths)
    valid_all = np.concatenate([ps.valid for ps in poses])
    rot = np.rad2deg(np.concatenate([ps.rotation for ps in poses]))
    nose_all = np.concatenate([v[:, 0] for v in rigid_view])
    frontal = valid_all & (np.abs(rot[:, 1]) < 10) & (np.abs(rot[:, 0]) < 10)
    nose_ref = np.nanmedian(nose_all[frontal], axis=0) if frontal.any() else np.nanmedian(nose_all, axis=0)
    closed_yaw = np.concatenate(
        [
            np.rad2deg(ps.rotation[closed_mouth(tr.points) & ps.valid, 1])
            for tr, ps in zip(tracks, poses, strict=True)
        ]
    )
    closed_pitch = np.concatenate(
        [
            np.rad2deg(ps.rotation[closed_mouth(tr.points) & ps.valid, 0])
            for tr, ps in zip(tracks, poses, strict=True)
        ]
    )
    corners_all = np.concatenate(corners_view) if corners_view else np.zeros((0, 2, 2))
    closed_frontal = (np.abs(closed_yaw) < 10) & (np.abs(closed_pitch) < 10)
    corners_ref = np.nanmedian(corners_all[closed_frontal] if closed_frontal.any() else corners_all, axis=0)
    pair_pitch = np.concatenate(pair_pitch_list) if pair_pitch_list else np.zeros(0)

    def breakdown(angle: np.ndarray, pair_angle: np.ndarray, closed_angle: np.ndarray) -> dict:
        out = {}
        for lo, hi in ((0, 15), (15, 30), (30, 90)):
            sel = valid_all & (np.abs(angle) >= lo) & (np.abs(angle) < hi)
            jsel = (pair_angle >= lo) & (pair_angle < hi) & np.isfinite(jit)
            csel = (np.abs(closed_angle) >= lo) & (np.abs(closed_angle) < hi)
            out[f"{lo}-{hi}"] = {
                "frames": int(sel.sum()),
                "nose_base_rms_px": _rms(nose_all[sel] - nose_ref) if sel.any() else None,
                "image_jitter_px": _rms(jit[jsel]) if jsel.any() else None,
                "closed_frames": int(csel.sum()),
                "mouth_corner_rms_px": _rms((corners_all[csel] - corners_ref).reshape(-1, 2))
                if csel.any()
                else None,
            }
        return out

    by_yaw = breakdown(rot[:, 1], jit_yaw, closed_yaw)
    by_pitch = breakdown(rot[:, 0], pair_pitch, closed_pitch)

    result = {
        "data": str(data),
        "pattern": pattern,
        "clips": len(files),
        "frames": n_frames,
        "frames_with_pose": int(valid_all.sum()),
        "method": args.method,
        "smoothness": args.smoothness,
        "view": [nz.spec.width, nz.spec.height],
        "view_mouth_width_px": nz.spec.mouth_width,
        "view_px_per_mask_unit": round(nz.scale, 4),
        "mask_frames": mask.frames,
        "rigid_std_px": {name: spread([v[:, k] for v in rigid_view]) for k, name in enumerate(RIGID_LOWER)},
        "mouth_corners_closed": {
            "frames": len(w_all),
            "left_std_px": spread([v[:, 0] for v in corners_view]),
            "right_std_px": spread([v[:, 1] for v in corners_view]),
            "width_px_median": round(float(np.median(w_all)), 2) if len(w_all) else None,
            "width_px_std": round(float(np.std(w_all)), 2) if len(w_all) else None,
        },
        "image_jitter_px": _rms(jit[np.isfinite(jit)]) if np.isfinite(jit).any() else None,
        "by_yaw": by_yaw,
        "by_pitch": by_pitch,
        "pose_range_deg": {
            axis: [round(float(np.nanmin(rot[:, k])), 1), round(float(np.nanmax(rot[:, k])), 1)]
            for k, axis in enumerate(("rx", "ry", "rz"))
        },
        "rigid_residual_px_median": round(
            float(np.nanmedian(np.concatenate([ps.residual for ps in poses]))), 3
        ),
        "ms_per_frame": {
            "decode": round(1000 * t_decode / n_frames, 3),
            "landmarks": round(1000 * t_lm / n_frames, 3),
            "pose": round(1000 * t_pose / n_frames, 3),
            "normalize": round(1000 * t_norm / max(int(valid_all.sum()), 1), 3),
        },
        "mask_build_s": round(t_mask, 3),
    }
    print(json.dumps(result))


def _rms(x: np.ndarray) -> float:
    """Root mean square of the vectors (rows) or values of ``x``."""
    x = np.asarray(x, np.float64)
    sq = np.sum(x * x, axis=1) if x.ndim == 2 else x * x
    return round(float(np.sqrt(np.nanmean(sq))), 3)


if __name__ == "__main__":
    main()
