"""The AAM evaluation protocol of thesis sec. 2.3.1 on normalized mouth images (Fig. 2.10 and its figures).

40 training images are chosen automatically from a database of mouth images (``select_training_images``),
100 more are drawn at random as test images; both carry "manual" landmarks (MediaPipe FaceMesh lips, the
role of the hand-placed marks in the thesis). The AAM is refined on the 40; an extended AAM refined on all
140 defines the ground truth of the 100 test images. Prints one JSON object: manual-vs-ground-truth error,
detection error of the refined and the non-refined 40-image model (pixels: mean, std, max), refinement
iterations and corrections, and the fitting time per image; ``*_settled_px``: the same after the build's
closure step (``settle_inner_lips``) on detections and ground truth. ``--plots DIR`` writes the Fig. 2.10-style plot.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/aam_protocol.py [--data ../shared/data/grid_s1/train] [--plots out/]

(one BLAS thread: the fitting target is per image on one core; a database build fits in parallel processes).

Until the speaker database exists, the images are stand-ins: similarity crops of GRID frames (eye-based
rotation and scale, the clip's median mouth centre, mouth ~60 px wide in 128x96) with the MediaPipe lips
mapped into them. ``grid_mouth_database`` is the only image source; swap it for the database reader.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from talkinghead.vision.aam import fitting, model, scheme, training

OUTER = [61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185]
INNER = [78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191]
EYES = (33, 133, 362, 263)  # outer and inner corner of the left eye, inner and outer corner of the right eye


def _facemesh_clip(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """All frames of one video (T, H, W, 3 uint8) and their FaceMesh points (T, 478, 2; NaN where no face)."""
    import av
    import mediapipe as mp

    frames = np.stack([f.to_ndarray(format="rgb24") for f in av.open(str(path)).decode(video=0)])
    points = np.full((len(frames), 478, 2), np.nan)
    scale = np.array([frames.shape[2], frames.shape[1]], float)
    with mp.solutions.face_mesh.FaceMesh(
        static_image_mode=False, refine_landmarks=True, max_num_faces=1
    ) as fm:
        for t, frame in enumerate(frames):
            found = fm.process(frame).multi_face_landmarks
            if found:
                points[t] = np.array([(q.x, q.y) for q in found[0].landmark]) * scale - 0.5  # pixel centres
    return frames, points


def mouth_crops(
    frames: np.ndarray, points: np.ndarray, size: tuple[int, int] = (128, 96), width: float = 60.0
) -> tuple[np.ndarray, np.ndarray]:
    """Similarity-normalized mouth crops of one clip and their 20 AAM lip landmarks.

    Rotation and scale come from the eye corners of each frame; the crop centre is the clip's median mouth
    centre in that eye frame, and the scale puts the clip's median mouth width at ``width`` pixels.
    Frames without a face are dropped. Returns images (N, h, w, 3) uint8 and landmarks (N, 20, 2).
    """
    import cv2

    ok = np.isfinite(points).all(axis=(1, 2))
    frames, points = frames[ok], points[ok]
    left = points[:, list(EYES[:2])].mean(axis=1)
    right = points[:, list(EYES[2:])].mean(axis=1)
    axis = right - left
    dist = np.linalg.norm(axis, axis=1)
    ux = axis / dist[:, None]
    uy = np.stack([-ux[:, 1], ux[:, 0]], axis=1)
    centre_eye = (left + right) / 2
    mouth = (points[:, 61] + points[:, 291]) / 2
    rel = mouth - centre_eye
    down = np.median(np.einsum("nk,nk->n", rel, uy) / dist)
    across = np.median(np.einsum("nk,nk->n", rel, ux) / dist)
    ratio = np.median(np.linalg.norm(points[:, 291] - points[:, 61], axis=1) / dist)
    w, h = size
    images, lips = [], []
    for frame, pts, d, ex, ey, c in zip(frames, points, dist, ux, uy, centre_eye, strict=True):
        s = width / (ratio * d)
        origin = c + d * (across * ex + down * ey)
        rot = np.stack([ex, ey]) * s  # rows: crop x and y axes
        affine = np.hstack([rot, (np.array([w / 2, h / 2]) - rot @ origin)[:, None]])
        images.append(
            cv2.warpAffine(frame, affine, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        )
        mapped = pts @ affine[:, :2].T + affine[:, 2]
        lips.append(scheme.lips_from_mediapipe(mapped[OUTER], mapped[INNER]))
    return np.stack(images), np.stack(lips)


def grid_mouth_database(
    data: Path, clips: int = 40, every: int = 1, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stand-in mouth-image database: crops of ``clips`` GRID videos spread over the folder.

    Returns images (N, 96, 128, 3) uint8, their MediaPipe landmarks (N, 20, 2) and the clip index of each image.
    """
    videos = sorted(
        p for p in data.iterdir() if p.suffix in (".mpg", ".mp4", ".avi") and "uncrop" not in p.name
    )
    if not videos:
        sys.exit(f"no videos (.mpg, .mp4, .avi) in {data}")
    pick = np.random.default_rng(seed).choice(len(videos), size=min(clips, len(videos)), replace=False)
    images, lips, clip_of = [], [], []
    for k, i in enumerate(sorted(pick)):
        frames, points = _facemesh_clip(videos[i])
        im, lm = mouth_crops(frames[::every], points[::every])
        images.append(im)
        lips.append(lm)
        clip_of.append(np.full(len(im), k))
    return np.concatenate(images), np.concatenate(lips), np.concatenate(clip_of)


def speaker_mouth_database(speaker: Path, limit: int = 6000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The normalized mouths of a built speaker database with MediaPipe's lips in the view (the build
    keeps them as ``models/lips_mediapipe``): the real material of the study. At most ``limit``
    valid frames, drawn evenly."""
    from talkinghead.database.store import open_speaker

    spk = open_speaker(speaker)
    init = spk.model("lips_mediapipe")["landmarks"]
    rows = np.flatnonzero(spk.frames.valid & np.isfinite(init).all(axis=(1, 2)))
    rows = rows[:: max(1, len(rows) // limit)]
    images, _ = spk.mouths(rows)
    codes = np.unique(spk.frames.utterance[rows], return_inverse=True)[1]
    return np.asarray(images), init[rows].astype(float), codes


def _stats(res: training.Refinement) -> dict[str, object]:
    return {
        "iterations": len(res.corrections),
        "converged": res.converged,
        "mean_correction_px": [round(float(c), 3) for c in res.corrections[:, 0]],
        "mean_correction_x_px": [round(float(c), 3) for c in res.corrections[:, 1]],
        "mean_correction_y_px": [round(float(c), 3) for c in res.corrections[:, 2]],
        "total_correction_px": round(
            float(np.linalg.norm(res.landmarks - res.trajectories[0], axis=-1).mean()), 3
        ),
    }


def _rounded(d: dict[str, float]) -> dict[str, float]:
    return {k: round(v, 3) for k, v in d.items()}


def plot(result: training.ProtocolResult, images: np.ndarray, landmarks: np.ndarray, out: Path) -> list[str]:
    """Fig. 2.10-style refinement plot and an overlay of test detections; returns the written files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ref = result.refinement
    traj = ref.trajectories  # (iters + 1, N, 20, 2)
    corner_move = np.linalg.norm(traj[-1, :, scheme.LEFT_CORNER] - traj[0, :, scheme.LEFT_CORNER], axis=-1)
    k = int(np.argmax(corner_move))  # the training image whose left mouth corner moved most
    it = np.arange(len(traj))
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].plot(it, traj[:, k, scheme.LEFT_CORNER, 0], "o-")
    ax[0].set(
        title=f"(a) x of the left mouth corner (image {result.train[k]})", xlabel="iteration", ylabel="x [px]"
    )
    ax[1].plot(it, traj[:, k, scheme.LEFT_CORNER, 1], "o-", color="C1")
    ax[1].set(title="(b) y of the left mouth corner", xlabel="iteration", ylabel="y [px]")
    steps = np.arange(1, len(ref.corrections) + 1)
    ax[2].plot(steps, ref.corrections[:, 1], "o-", label="|dx|")
    ax[2].plot(steps, ref.corrections[:, 2], "s-", label="|dy|")
    ax[2].plot(steps, ref.corrections[:, 0], "^-", label="euclidean")
    ax[2].set(title="mean landmark correction (40 training images)", xlabel="iteration", ylabel="px")
    ax[2].legend()
    fig.tight_layout()
    files = [out / "aam_refinement.png"]
    fig.savefig(files[0], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    for a, j in zip(axes.ravel(), np.linspace(0, len(result.test) - 1, axes.size).astype(int), strict=True):
        i = result.test[j]
        a.imshow(images[i])
        for pts, style, name in (
            (landmarks[i], "g+", "manual (MediaPipe)"),
            (result.ground_truth[j], "wx", "ground truth (140-image AAM)"),
            (result.detected[j], "r.", "refined 40-image AAM"),
        ):
            a.plot(pts[:, 0], pts[:, 1], style, ms=5, label=name)
        box = np.r_[result.ground_truth[j].min(0) - 8, result.ground_truth[j].max(0) + 8]
        a.set(xlim=(box[0], box[2]), ylim=(box[3], box[1]), xticks=[], yticks=[], title=f"test image {i}")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="lower center", ncol=3)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    files.append(out / "aam_detection.png")
    fig.savefig(files[1], dpi=110)
    plt.close(fig)
    return [str(f) for f in files]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/grid_s1/train"
    )
    ap.add_argument("--speaker", type=Path, default=None, help="use this built speaker database instead")
    ap.add_argument("--clips", type=int, default=40, help="videos in the stand-in database")
    ap.add_argument("--every", type=int, default=1, help="keep every n-th frame")
    ap.add_argument("--seed", type=int, default=0, help="clip choice and test-image draw")
    ap.add_argument("--variance", type=float, default=0.97, help="variance kept by each PCA")
    ap.add_argument("--plots", type=Path, default=None, help="write the Fig. 2.10-style plots here")
    args = ap.parse_args()

    t0 = time.perf_counter()
    if args.speaker is not None:
        images, landmarks, clip_of = speaker_mouth_database(args.speaker)
    else:
        images, landmarks, clip_of = grid_mouth_database(args.data, args.clips, args.every, args.seed)
    t_load = time.perf_counter() - t0

    t0 = time.perf_counter()
    res = training.protocol(images, landmarks, seed=args.seed, variance=args.variance)
    t_protocol = time.perf_counter() - t0

    t0 = time.perf_counter()
    model.build(images[res.train], res.refinement.landmarks, variance=args.variance)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    fitted = fitting.fit_many(res.refinement.model, images, landmarks)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    fitting.settle_inner_lips(images, fitted.landmarks, landmarks)
    t_settle = time.perf_counter() - t0
    # the build's closure step (settle_inner_lips, MediaPipe = the manual marks as reference) on both sides
    test_manual = landmarks[res.test]
    settled = fitting.settle_inner_lips(images[res.test], res.detected, test_manual)
    truth_settled = fitting.settle_inner_lips(images[res.test], res.ground_truth, test_manual)

    m = res.refinement.model
    report = {
        "figure": "thesis sec. 2.3.1: AAM accuracy study (Fig. 2.10, 1.15 / 0.44 / 0.17 px in the thesis)",
        "data": str(args.speaker or args.data),
        "database": {
            "images": len(images),
            "clips": int(clip_of.max() + 1),
            "size_wh": [images.shape[2], images.shape[1]],
        },
        "train_images": len(res.train),
        "test_images": len(res.test),
        "manual_vs_ground_truth_px": _rounded(res.manual_error),
        "detection_refined_px": _rounded(res.detection_error),
        "detection_unrefined_px": _rounded(res.detection_error_unrefined),
        "detection_refined_settled_px": _rounded(training.error_stats(settled, truth_settled)),
        "manual_vs_ground_truth_settled_px": _rounded(training.error_stats(test_manual, truth_settled)),
        "refinement_40": _stats(res.refinement),
        "refinement_140": _stats(res.extended),
        "model": {
            "variance": args.variance,
            "shape_modes": int(m.shape_var.size),
            "texture_modes": int(m.texture_var.size),
            "combined_modes": int(m.combined_var.size),
            "texture_pixels": len(m.pixels),
            "triangles": len(m.triangles),
        },
        "fit_ms_per_image": round(1e3 * t_fit / len(images), 3),
        "fit_iterations_mean": round(float(fitted.iterations.mean()), 2),
        "settle_ms_per_image": round(1e3 * t_settle / len(images), 3),
        "fit_ms_per_test_image_in_protocol": round(res.fit_ms, 3),
        "build_s_40_images": round(t_build, 3),
        "protocol_s": round(t_protocol, 1),
        "load_s": round(t_load, 1),
    }
    if args.plots:
        report["plots"] = plot(res, images, landmarks, args.plots)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
