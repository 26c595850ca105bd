"""What shape-corrected mouths show, measured again (:mod:`talkinghead.synthesis.shape`).

A corrected mouth is a new image, so its features are not those of the database row it came from,
nor simply the shape it was warped to: each corrected mouth is analysed as the build analyses a
recorded one, the speaker's AAM fitted to the image (from the warped shape) and its inner contours
closed where an independent detector sees contact (the MediaPipe lips of the row, moved by the same
warp as its pixels), then its lip heights measured and its PCA coefficients projected. The frames
left as selected keep the database's features, which are the measurements of those very images.
"""

from __future__ import annotations

import numpy as np

from talkinghead.database.layout import MODELS
from talkinghead.database.store import Speaker
from talkinghead.evaluate.trajectories import Trajectories
from talkinghead.synthesis.morph import (
    junction_plan,
    linked_rows,
    morphed_features,
    morphed_mouths,
    warp_points,
)
from talkinghead.synthesis.mouth import Selection
from talkinghead.synthesis.shape import ShapePlan, reshaped_mouths
from talkinghead.vision.aam.fitting import fit_many, settle_inner_lips
from talkinghead.vision.aam.model import AAM
from talkinghead.vision.aam.scheme import N_POINTS, lip_layout
from talkinghead.vision.geometry import lip_geometry


def remeasured(speaker: Speaker, selection: Selection, plan: ShapePlan, shown: Trajectories) -> Trajectories:
    """``shown`` (the trajectories of ``selection`` as selected) with every frame that ``plan``
    corrects measured again on its corrected image."""
    frames = np.flatnonzero(plan.corrected)
    if frames.size == 0:
        return shown
    wanted = set(frames.tolist())
    images, alphas = [], []
    for k, (rgb, alpha) in enumerate(reshaped_mouths(morphed_mouths(speaker, selection), plan)):
        if k in wanted:
            images.append(rgb)
            alphas.append(alpha)
    images_a, alphas_a = np.stack(images), np.stack(alphas)
    w, h = speaker.mouth_size
    mediapipe = speaker.model("lips_mediapipe")["landmarks"].astype(np.float64)
    jplan = junction_plan(selection, linked=linked_rows(speaker))
    seen = morphed_features(mediapipe.reshape(len(mediapipe), -1), selection.rows, jplan)
    seen = seen.reshape(len(seen), N_POINTS, 2)[frames]
    moved = np.stack(
        [warp_points(seen[i], h, w, plan.source[k], plan.target[k]) for i, k in enumerate(frames)]
    )
    aam = AAM.load(speaker.path / MODELS / "aam.npz")
    fitted = fit_many(aam, images_a, plan.target[frames]).landmarks
    lips = settle_inner_lips(images_a, fitted, moved)
    geometry = lip_geometry(lips, lip_layout())
    inner = np.array(shown.inner_height, dtype=np.float64)
    outer = np.array(shown.outer_height, dtype=np.float64)
    inner[frames] = geometry.inner_height
    outer[frames] = geometry.outer_height
    pca = None
    if shown.pca is not None:
        pca = np.array(shown.pca, dtype=np.float64)
        pca[frames] = speaker.pca().transform(images_a, alphas_a)[:, : pca.shape[1]]
    return Trajectories(inner, outer, pca, shown.valid)
