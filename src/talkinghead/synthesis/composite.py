"""How a mouth image is lit to meet the background it is pasted on (thesis 2.2.1, Fig. 2.4).

The thesis' viewers told synthesized videos apart by lighting changes on the cheeks and the neck,
where a mouth recorded in one frame is pasted onto a face lit for another. Two things keep that
from showing here, besides the pasting region itself (:mod:`talkinghead.vision.region`: skin only,
inside the face outline, at every pose):

* **The light of every mouth is matched** (:class:`Lighting`): the mouth image and the background
  frame's own normalized view show the same skin in the same place, so their ratio is the lighting
  difference wherever the lips are not (the lip zone, where any lip of the database can be). A
  smooth per-channel gain, the ratio of the two images' local means over the *whole* overlap
  (normalized convolution), multiplies the mouth image: the pasted skin takes the background's
  light at the scale of the gain's blur, while the lips and everything finer keep the mouth's own.
  A gain from a ring at the region's edge alone would extrapolate into the cheeks and smear them.
  The blur is the finest one tried (:data:`SIGMA` coarse pixels); coarser blurs and a quadratic field
  fitted over the overlap were no better (``benchmarks/composite.py``; figures in
  benchmarks/RESULTS.md).
* **Mouths are chosen from recordings lit like the background** (:func:`lighting_costs`): a smooth
  gain cannot move a highlight or a shadow edge (a side light on the cheek). Each utterance's
  shading layout (:func:`~talkinghead.vision.region.shading_layout`) is compared with the
  background recording's; recordings of another lighting cost more in the unit selection.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError

GRID = 4
"""The gain is estimated on a grid this many times coarser than the view (block means)."""
SIGMA = 1.0
"""Blur of the gain's local means, in coarse pixels (× :data:`GRID` view pixels)."""
GAIN_LIMITS = (0.5, 2.0)
"""The light match never darkens or brightens a mouth image by more than this."""
LIGHTING_TOLERANCE = 0.06
"""Shading layouts of two recordings closer than this (mean absolute difference of log colour)
count as one lighting: about the spread among the utterances of one recording session (GRID s1,
VidTIMIT fadg0), well below the difference between separate sessions (HDTF's Obama)."""


@dataclass(frozen=True, eq=False)
class Lighting:
    """Matches the light of mouth images to background frames in one mouth view (see the module
    docstring). ``weight`` (h, w) float32: where the match may look (the pasting region without the
    lip zone); it is multiplied per frame by what both images show."""

    weight: np.ndarray
    sigma: float = SIGMA

    @classmethod
    def for_region(cls, region: np.ndarray, zone: np.ndarray) -> Lighting:
        """The light match of a view whose pasting region is ``region`` and lip zone ``zone``."""
        weight = (np.asarray(region, np.float32) * ~np.asarray(zone, bool)).astype(np.float32)
        if weight.sum() < 50:
            raise InputError("light match: the pasting region leaves too little skin beside the lips")
        return cls(weight=weight)

    @property
    def _coarse(self) -> tuple[int, int]:
        h, w = self.weight.shape
        return max(w // GRID, 1), max(h // GRID, 1)

    def gain(self, mouth: np.ndarray, reference: np.ndarray, visible: np.ndarray) -> np.ndarray | None:
        """(h, w, 3) float32 smooth per-channel gain that lights ``mouth`` (h, w, 3) like
        ``reference`` (h, w, 3, the background's own view) where both are ``visible`` (h, w float32):
        the ratio of their weighted local means, tending to the ratio of their global means far
        from any weight, clipped to :data:`GAIN_LIMITS`. ``None`` when nothing is visible."""
        h, w = self.weight.shape
        coarse = self._coarse
        wt = self.weight * visible
        lo_w = cv2.resize(wt, coarse, interpolation=cv2.INTER_AREA)
        total = float(lo_w.sum())
        if total <= 1e-3:
            return None
        wt3 = wt[..., None]
        # INTER_AREA averages whole blocks: the coarse grids keep the weighted sums (up to GRID²)
        lo_m = cv2.resize(np.multiply(wt3, mouth, dtype=np.float32), coarse, interpolation=cv2.INTER_AREA)
        lo_r = cv2.resize(np.multiply(wt3, reference, dtype=np.float32), coarse, interpolation=cv2.INTER_AREA)
        gm = lo_m.reshape(-1, 3).sum(axis=0) / total
        gr = lo_r.reshape(-1, 3).sum(axis=0) / total
        sw = cv2.GaussianBlur(lo_w, (0, 0), self.sigma)
        sm = cv2.GaussianBlur(lo_m, (0, 0), self.sigma)
        sr = cv2.GaussianBlur(lo_r, (0, 0), self.sigma)
        tau = np.float32(0.1 * max(float(sw.max()), 1e-6))
        gain = (sr + tau * gr) / np.maximum(sm + tau * gm, np.float32(1e-3))
        np.clip(gain, GAIN_LIMITS[0], GAIN_LIMITS[1], out=gain)
        return cv2.resize(gain, (w, h), interpolation=cv2.INTER_LINEAR)

    def correct(
        self, mouth: np.ndarray, reference: np.ndarray, visible: np.ndarray, work: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``mouth`` (h, w, 3) uint8 lit like ``reference`` (:meth:`gain`) and the gain used: a new
        uint8 image (``work``: an (h, w, 3) float32 buffer), or ``mouth`` itself and ``None`` when
        nothing is visible. Each frame is matched on its own: the mouth's light jumps at a junction
        and its gain must jump with it (carrying part of the last frame's gain over raises the
        flicker, ``benchmarks/composite.py``)."""
        gain = self.gain(mouth, reference, visible)
        if gain is None:
            return mouth, None
        np.multiply(mouth, gain, out=work, dtype=np.float32)
        np.clip(work, 0.0, 255.0, out=work)
        return np.rint(work).astype(np.uint8), gain


def lighting_cost(layouts: np.ndarray, reference: np.ndarray, weight: float) -> np.ndarray:
    """(U,) ``weight · max(0, d − LIGHTING_TOLERANCE)`` of every shading layout ``layouts`` (U, D)
    against ``reference`` (D,), ``d`` their mean absolute difference over the cells both show (NaN
    elsewhere; 0 where they share none)."""
    lay = np.asarray(layouts, np.float64)
    ref = np.asarray(reference, np.float64)
    if lay.ndim != 2 or ref.shape != (lay.shape[1],):
        raise InputError(
            f"lighting cost: layouts {lay.shape} and reference {ref.shape} must be (U, D) and (D,)"
        )
    both = np.isfinite(lay) & np.isfinite(ref)[None]
    diff = np.where(both, np.abs(lay - ref[None]), 0.0).sum(axis=1) / np.maximum(both.sum(axis=1), 1)
    return weight * np.maximum(diff - LIGHTING_TOLERANCE, 0.0)


def lighting_costs(speaker: Speaker, background: str, weight: float) -> np.ndarray | None:
    """(N,) the extra target cost of every database row when mouths are pasted onto the background
    recording ``background``: the :func:`lighting_cost` of the row's utterance against the
    background's. ``None`` when the database has no shading model (built before it existed) or
    ``weight`` is 0."""
    if weight == 0 or not speaker.has_model("shading"):
        return None
    names, layout = speaker.typed_model(
        "shading", lambda a: ([str(u) for u in a["utterances"]], np.asarray(a["layout"], np.float64))
    )
    if background not in names:
        raise InputError(f"{speaker.path}: no shading of the background {background!r}; rebuild the database")
    per_utt = lighting_cost(layout, layout[names.index(background)], weight)
    utt = np.asarray(speaker.frames.utterance).astype(str)
    known, code = np.unique(utt, return_inverse=True)
    of_known = np.array([per_utt[names.index(u)] if u in names else 0.0 for u in known])
    return of_known[code]
