"""Per-frame mouth trajectories of one sequence, and the input checks of the objective metrics
(thesis sec. 5.1 "Objective Evaluation").

The synthesis is driven by the phones and durations of a real recording left out of the database;
both the synthesized and the real video are analysed with the same pipeline, giving per-frame
trajectories at the video frame rate (:class:`Trajectories`). The metrics of
:mod:`talkinghead.evaluate.objective` compare two such trajectories of the same utterance, frame by
frame; all functions are pure.

* **Tolerance**: ±1 frame at 25 fps, i.e. ``tolerance_s = 0.04`` s, scaled with the frame rate:
  ``floor(tolerance_s · fps)`` frames (2 frames at 50 fps, the thesis' observed maximal closure
  offset "40 ms at 50 Hz"), :func:`tolerance_frames`.
* **Invalid frames** (face not found, non-finite values): excluded from correlations and silence
  counts; for closures and turning points they are linearly interpolated from their valid
  neighbours (:func:`fill_invalid`), and turning points that fall on an invalid frame are dropped.
  A frame is valid only if it is valid in *both* sequences.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.series import as_1d, check_positive, frame_mask

TOLERANCE_S = 0.04
"""Default timing tolerance in seconds: ±1 frame at 25 fps."""


@dataclass(frozen=True)
class Trajectories:
    """Per-frame mouth parameters of one sequence at the video frame rate.

    ``inner_height`` and ``outer_height`` are lip heights in pixels of the normalized mouth image
    (``inner_height`` is 0 at a closure), ``pca`` the PCA coefficients ``(N, K)`` (optional) and
    ``valid`` marks frames where the face was found (optional, default all valid).
    """

    inner_height: np.ndarray
    outer_height: np.ndarray
    pca: np.ndarray | None = None
    valid: np.ndarray | None = None

    def __post_init__(self) -> None:
        inner = as_1d(self.inner_height, "inner_height")
        outer = as_1d(self.outer_height, "outer_height")
        if outer.shape != inner.shape:
            raise InputError(
                f"outer_height has {outer.size} frames but inner_height has {inner.size}: "
                "give one value per frame for both"
            )
        object.__setattr__(self, "inner_height", inner)
        object.__setattr__(self, "outer_height", outer)
        if self.pca is not None:
            pca = np.asarray(self.pca, dtype=np.float64)
            if pca.ndim == 1:
                pca = pca[:, None]
            if pca.ndim != 2 or pca.shape[0] != inner.size or pca.shape[1] == 0:
                raise InputError(
                    f"pca must be (frames, components) with {inner.size} frames, got shape {pca.shape}"
                )
            object.__setattr__(self, "pca", pca)
        object.__setattr__(self, "valid", frame_mask(self.valid, inner.size))

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.inner_height.size)

    @property
    def mask(self) -> np.ndarray:
        """Frames that are valid and have finite lip heights."""
        assert self.valid is not None
        return self.valid & np.isfinite(self.inner_height) & np.isfinite(self.outer_height)


def trajectories_from_columns(table: Mapping[str, Any]) -> Trajectories:
    """Build :class:`Trajectories` from columns named like ``frames.parquet`` (DESIGN.md).

    ``table`` maps ``inner_height``, ``outer_height`` and optionally ``pca`` (one list of floats per
    frame) and ``valid`` to per-frame columns (a dict of arrays or a pandas DataFrame).
    """
    for key in ("inner_height", "outer_height"):
        if key not in table:
            raise InputError(f"the trajectory table has no column {key!r}")
    pca = None
    if "pca" in table:
        rows = [np.asarray(r, dtype=np.float64) for r in table["pca"]]
        if rows:
            if len({r.shape for r in rows}) != 1:
                raise InputError("the 'pca' column must hold the same number of coefficients in every frame")
            pca = np.stack(rows)
    valid = np.asarray(table["valid"], dtype=bool) if "valid" in table else None
    return Trajectories(
        inner_height=np.asarray(table["inner_height"], dtype=np.float64),
        outer_height=np.asarray(table["outer_height"], dtype=np.float64),
        pca=pca,
        valid=valid,
    )


def tolerance_frames(fps: float, tolerance_s: float = TOLERANCE_S) -> int:
    """The timing tolerance in whole frames: ``floor(tolerance_s · fps)`` (±1 frame at 25 fps)."""
    fps = check_positive(fps, "fps")
    if not math.isfinite(tolerance_s) or tolerance_s < 0:
        raise InputError(f"tolerance_s must be >= 0 seconds, got {tolerance_s!r}")
    return math.floor(tolerance_s * fps + 1e-9)


def fill_invalid(x: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """Linearly interpolate the invalid (or non-finite) frames of ``x`` from their valid neighbours."""
    ok = np.isfinite(x) & frame_mask(valid, x.size)
    if not ok.any():
        raise InputError("the trajectory has no valid frame")
    if ok.all():
        return x
    t = np.arange(x.size)
    return np.interp(t, t[ok], x[ok])
