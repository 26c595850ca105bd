"""What shape-corrected mouths show, measured again (:mod:`talkinghead.synthesis.shape`).

A corrected mouth is a new image, so its features are not those of the database row it came from,
nor simply the shape it was warped to: each corrected mouth is analysed as the build analyses a
recorded one, the speaker's AAM fitted to the image (from the warped shape) and its inner contours
closed where an independent detector sees contact (the MediaPipe lips of the row, moved by the same
warp as its pixels), then its lip heights measured and its PCA coefficients projected. The frames
left as selected keep the database's features, which are the measurements of those very images.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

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
from talkinghead.vision.pca import MouthPCA

Mouths = Sequence[tuple[np.ndarray, np.ndarray]]
"""The ``(rgb, alpha)`` mouths of every output frame, as rendered."""


@dataclass(frozen=True, eq=False)
class Remeasure:
    """What measuring corrected mouths again needs of a speaker (its AAM, PCA, MediaPipe lips and
    linked rows), read once for every recording of an evaluation (:meth:`of`)."""

    speaker: Speaker
    aam: AAM
    pca: MouthPCA
    mediapipe: np.ndarray  # (N, 40) float64: each row's MediaPipe lips in the view, flat
    linked: np.ndarray

    @staticmethod
    def of(speaker: Speaker, linked: np.ndarray | None = None) -> Remeasure:
        """Read once from ``speaker``; ``linked`` its :func:`linked_rows` when the caller has them."""
        lips = speaker.typed_model("lips_mediapipe", lambda a: np.asarray(a["landmarks"], np.float64))
        return Remeasure(speaker, speaker.aam(), speaker.pca(), lips.reshape(len(lips), -1),
                         linked_rows(speaker) if linked is None else linked)  # fmt: skip

    def rendered(self, selection: Selection, plan: ShapePlan, shown: Trajectories) -> Trajectories:
        """:meth:`__call__` on the mouths of ``selection`` rendered with ``plan`` (none are rendered
        when the plan corrects nothing)."""
        if not plan.corrected.any():
            return shown
        return self(selection, plan, shown, list(reshaped_mouths(morphed_mouths(self.speaker, selection), plan)))

    def __call__(
        self, selection: Selection, plan: ShapePlan, shown: Trajectories, mouths: Mouths
    ) -> Trajectories:
        """``shown`` (the trajectories of ``selection`` as selected) with every frame that ``plan``
        corrects measured again on its corrected image (``mouths``: every output frame's, as rendered
        with ``plan``)."""
        frames = np.flatnonzero(plan.corrected)
        if frames.size == 0:
            return shown
        images = np.stack([mouths[k][0] for k in frames])
        alphas = np.stack([mouths[k][1] for k in frames])
        w, h = self.speaker.mouth_size
        jplan = junction_plan(selection, linked=self.linked)
        seen = morphed_features(self.mediapipe, selection.rows, jplan).reshape(-1, N_POINTS, 2)[frames]
        moved = np.stack(
            [warp_points(seen[i], h, w, plan.source[k], plan.target[k]) for i, k in enumerate(frames)]
        )
        fitted = fit_many(self.aam, images, plan.target[frames]).landmarks
        geometry = lip_geometry(settle_inner_lips(images, fitted, moved), lip_layout())
        inner = np.array(shown.inner_height, dtype=np.float64)
        outer = np.array(shown.outer_height, dtype=np.float64)
        inner[frames] = geometry.inner_height
        outer[frames] = geometry.outer_height
        pca = None
        if shown.pca is not None:
            pca = np.array(shown.pca, dtype=np.float64)
            pca[frames] = self.pca.transform(images, alphas)[:, : pca.shape[1]]
        return Trajectories(inner, outer, pca, shown.valid)


def remeasured(speaker: Speaker, selection: Selection, plan: ShapePlan, shown: Trajectories) -> Trajectories:
    """:class:`Remeasure` of one selection: its mouths rendered with ``plan`` and the corrected ones
    measured again (an evaluation of many recordings builds one :class:`Remeasure` for all)."""
    return Remeasure.of(speaker).rendered(selection, plan, shown)
