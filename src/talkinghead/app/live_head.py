"""The head of a live session cut short: what :class:`~talkinghead.synthesis.pipeline.Synthesizer` does
not offer yet, done from outside it (these belong in ``synthesis``; see the note below).

A live stream renders ahead of what is shown, and stops a plan part-way (an interrupt, or resting
frames abandoned because speech is waiting). The synthesizer's head track continues from the *end*
of the last plan it made, so the next plan would start where the abandoned one would have ended: a
jump. :func:`stop_at` sets the track to continue from the frame that was shown last instead, and
drops the renderer's per-frame data of the pieces left unfinished (they would stay cached otherwise).
:func:`resting` is :meth:`~talkinghead.synthesis.pipeline.Synthesizer.resting_frames` with its
backdrop returned too, which :func:`stop_at` needs.

Note for ``synthesis``: this reaches into ``HeadTrack._last``/``_shown``, ``Renderer._caches`` and
two private helpers; a public ``Synthesizer.resting_plan(n)`` and ``Synthesizer.stop_at(backdrop,
frame)`` would replace this module.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from talkinghead.errors import InputError
from talkinghead.synthesis.backdrop import Backdrop, _still
from talkinghead.synthesis.pipeline import Synthesizer


def check_live(synth: Synthesizer) -> None:
    """A live session needs resting frames: flexible head motion (:class:`InputError` otherwise)."""
    if synth.track is None:
        raise InputError("this speaker cannot rest between utterances (it has no head-motion patterns and "
                         "replays one background); a live session needs a speaker built from recordings "
                         "with head motion")  # fmt: skip


def resting(synth: Synthesizer, frames: int) -> tuple[Backdrop, Iterator[np.ndarray]]:
    """``frames`` frames of the speaker not speaking (as :meth:`Synthesizer.resting_frames`), and
    their backdrop (planned at once; the frames are rendered as they are taken)."""
    check_live(synth)
    assert synth.track is not None
    backdrop = synth.track.resting(frames)

    def shown() -> Iterator[np.ndarray]:
        if "speaking" in backdrop.tags:
            yield from synth.frames(synth._silent_plan(backdrop))
            return
        for piece, _ in synth._prepared_pieces(backdrop):
            yield from piece.frames
            synth.renderer.forget(piece)

    return backdrop, shown()


def stop_at(synth: Synthesizer, backdrop: Backdrop, frame: int) -> None:
    """Make the head continue from output ``frame`` of ``backdrop`` (the last one shown of a plan
    abandoned there). Within a join's morph the recorded frame of the window at that time stands in
    (the morph was on its way between two recorded frames: the next join starts a little off it)."""
    track = synth.track
    if track is None:
        return
    frame = int(np.clip(frame, 0, backdrop.frame_count - 1))
    i = int(np.searchsorted(backdrop.starts, frame, side="right")) - 1
    w = backdrop.windows[i]
    k = min(frame - backdrop.starts[i], w.frames - 1)
    track._last = _still(track.patterns, track.rows, w, k)
    track._shown = None  # its one-frame background is read from the database when the next join needs it
    forget_pieces(synth)


def forget_pieces(synth: Synthesizer) -> None:
    """Drop the renderer's per-frame data of the background pieces of plans left unfinished (a
    finished one forgets its own), keeping its default background's."""
    renderer = synth.renderer
    for bg in list(renderer._caches):
        if bg is not renderer._background:
            renderer.forget(bg)
