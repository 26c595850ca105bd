"""``say --debug-composite DIR``: what went into every pasted frame, as pictures.

Per output frame ``NNNNNN``:

* ``NNNNNN.png``: five tiles in the mouth view (2× enlarged), left to right: the background frame's
  own view, the mouth image as selected, the mouth relit for this background, the light match's gain
  (grey 128 is 1; each channel's log₂ gain × 64 about it, so brighter means brightened, a coloured
  tint means one channel changed more than the others), and the pasting alpha;
* ``NNNNNN_mask.png``: the opacity the mouth covered the output frame with (frame size);
* ``frames.jsonl``: one line per frame, ``{"frame", "row", "utterance", "source_frame",
  "background_frame", "gain_min", "gain_max"}`` (the gain's range per channel inside the alpha).

The folder appears complete or not at all: it is written as ``DIR.partial`` and renamed at the end.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.render import CompositeParts

ENLARGE = 2
"""Mouth-view tiles are enlarged this many times (nearest neighbour: every pixel stays visible)."""
LABELS = ("background", "selected", "relit", "gain", "alpha")


def gain_image(gain: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) uint8 picture of a gain field: ``128 + 64 · log₂ gain`` per channel (1 → grey 128)."""
    if gain is None:
        return np.full((*shape, 3), 128, np.uint8)
    return np.clip(128.0 + 64.0 * np.log2(np.maximum(gain, 1e-3)), 0, 255).astype(np.uint8)


def panel(parts: CompositeParts) -> np.ndarray:
    """The five labelled tiles of one frame side by side (RGB uint8)."""
    h, w = parts.alpha.shape
    alpha = np.repeat(np.rint(parts.alpha * 255.0).astype(np.uint8)[..., None], 3, axis=2)
    tiles = [parts.view, parts.mouth, parts.relit, gain_image(parts.gain, (h, w)), alpha]
    out = []
    for tile, label in zip(tiles, LABELS, strict=True):
        big = cv2.resize(tile, (w * ENLARGE, h * ENLARGE), interpolation=cv2.INTER_NEAREST)
        cv2.putText(big, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
        out.append(big)
    return np.hstack(out)


class CompositeDebugWriter:
    """Writes the debug pictures of one ``say`` run into a new folder (see the module docstring).

    Use as a context manager; ``DIR`` must not exist yet (or be an empty folder)."""

    def __init__(self, folder: str | os.PathLike, speaker: Speaker) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise InputError(f"{self.folder}: already exists; give a new folder for --debug-composite")
        if not self.folder.parent.is_dir():
            raise InputError(
                f"{self.folder}: the folder {self.folder.parent} does not exist; create it first"
            )
        self.speaker = speaker
        self._tmp = self.folder.with_name(self.folder.name + ".partial")
        self._lines: list[str] = []

    def __enter__(self) -> CompositeDebugWriter:
        shutil.rmtree(self._tmp, ignore_errors=True)
        self._tmp.mkdir()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            return
        (self._tmp / "frames.jsonl").write_text("".join(self._lines), encoding="utf-8")
        if self.folder.is_dir():
            self.folder.rmdir()  # empty, checked at the start
        os.replace(self._tmp, self.folder)

    def add(self, frame: int, row: int, parts: CompositeParts) -> None:
        """The pictures and the line of output frame ``frame`` (database ``row`` selected)."""
        name = f"{frame:06d}"
        _write_png(self._tmp / f"{name}.png", panel(parts))
        mask = np.rint(parts.frame_alpha * 255.0).astype(np.uint8)
        if not cv2.imwrite(str(self._tmp / f"{name}_mask.png"), mask):
            raise InputError(f"{self._tmp}: cannot write the debug pictures there")
        inside = parts.alpha > 0.5
        gain = parts.gain
        f = self.speaker.frames
        line = {
            "frame": frame,
            "row": row,
            "utterance": str(f.utterance[row]),
            "source_frame": int(f.frame[row]),
            "background_frame": parts.background_frame,
            "gain_min": None
            if gain is None or not inside.any()
            else [round(float(v), 3) for v in gain[inside].min(0)],
            "gain_max": None
            if gain is None or not inside.any()
            else [round(float(v), 3) for v in gain[inside].max(0)],
        }
        self._lines.append(json.dumps(line) + "\n")


def _write_png(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise InputError(f"{path.parent}: cannot write the debug pictures there")
