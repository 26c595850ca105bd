"""Flexible head motion across a speaker's consecutive plans (thesis ch. 4): what each plan's head does.

A :class:`HeadTrack` holds one speaker's patterns and where its head was last: each plan's motion
spans (from the tags, :func:`~talkinghead.synthesis.headmotion.motion_spans`) are selected to continue
from the last frame shown (:func:`~talkinghead.synthesis.headmotion.select_patterns`), laid out and
joined (:func:`~talkinghead.synthesis.backdrop.plan_backdrop`), and decoded piece by piece as they
are shown (:func:`~talkinghead.synthesis.backdrop.backdrop_pieces`). One talking head (one video, one
live stream) uses one track, so speech, listening and idle frames follow one another seamlessly.
"""

from __future__ import annotations

import collections
import functools
import logging
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import replace

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.backdrop import (
    Backdrop,
    JoinQuality,
    Still,
    backdrop_pieces,
    frames_of,
    one_frame,
    plan_backdrop,
    still_frame,
)
from talkinghead.synthesis.eyes import eyes_against_typical
from talkinghead.synthesis.headmotion import (
    KINDS,
    Window,
    load_patterns,
    motion_state,
    pattern_kind,
    select_patterns,
)
from talkinghead.synthesis.render import Background, background_video, load_background
from talkinghead.synthesis.transition import check_flow
from talkinghead.vision.scenes import scenes_of

log = logging.getLogger(__name__)

HEAD_MOTIONS = ("flexible", "repeated")
"""``flexible``: selected head-motion patterns joined by morphs (ch. 4, the default where the database
has speaking patterns); ``repeated``: one recorded background played forwards and backwards."""
DECODED_KEPT = 3
"""Recorded pieces a track keeps after decoding them (utterance, first row, frames): a live stream
stops a few frames behind the one rendered last, in that piece or the one before (the one after is
decoded ahead), and the next join starts from the frame shown there without decoding it again."""
CARRY_LEAST = 6
"""Frames a carry (:meth:`HeadTrack.continue_from`) shows at least: fewer left in the pattern, and the
next plan joins at once (its join would be needed before it could be made)."""
RESTING = {"listening": "medium", "idle": "idle", "speaking": None}
"""The pattern tags the head shows while the speaker is silent, in order of preference, with the
motion tag that selects each (:data:`~talkinghead.synthesis.headmotion.KINDS`)."""


class HeadTrack:
    """The head motion of one talking head: patterns, and the frame it shows last."""

    def __init__(self, speaker: Speaker, schedule: str = "hermite", flow: str = "fine"):
        """Reads the patterns and their scenes (a database built before scenes were stored: from
        the first frame of every recording that holds a pattern). ``schedule``: the joins' ``α``
        (:data:`~talkinghead.synthesis.transition.SCHEDULES`); ``flow``: their optical flow's detail
        (:data:`~talkinghead.synthesis.transition.FLOWS`)."""
        check_flow(flow)
        self.speaker = speaker
        self.schedule = schedule
        self.flow = flow
        self.rows = speaker.background_rows()
        self.eyes = eyes_against_typical(speaker.background_eyes())
        self.patterns = load_patterns(speaker)
        self.scenes = np.array([p.scene for p in self.patterns], np.int64)
        if (self.scenes < 0).any():
            self.scenes = self._scenes_now()
        self._streaming = False  # stopped part-way once (continue_from): it keeps what it decodes
        self.reset()

    def reset(self) -> None:
        """Forget where the head was and which scene it moves in: the next plan starts from a start
        pattern, in the scene its text's tags choose."""
        self._scene: int | None = None
        self._last: Still | None = None
        self._shown: tuple[tuple[str, int], Background] | None = None
        self._decoded: collections.deque[tuple[str, int, Background]] = collections.deque(maxlen=DECODED_KEPT)
        self._carry: Window | None = None  # frames the next plan shows on before its own (continue_from)

    def _scenes_now(self) -> np.ndarray:
        """The scene of every pattern, from the first frame of its recording (slow: one decode each)."""
        log.info("%s: labelling the scenes of its recordings (its build predates that; rebuild to skip this)",
                 self.speaker.path)  # fmt: skip
        utterances = sorted({p.utterance for p in self.patterns})
        firsts = [load_background(self.speaker, u, 0, 1).frames[0] for u in utterances]
        labels = dict(zip(utterances, scenes_of([background_video(self.speaker, u) for u in utterances], firsts),
                          strict=True))  # fmt: skip
        return np.array([labels[p.utterance] for p in self.patterns], np.int64)

    @property
    def tags(self) -> frozenset[str]:
        """The pattern tags the head can show: of its scene once it has moved, else of any scene."""
        return self._tags[self._scene]

    @functools.cached_property
    def _tags(self) -> dict[int | None, frozenset[str]]:
        """The pattern tags of each scene, and (None) of all."""
        out: dict[int | None, frozenset[str]] = {None: frozenset(p.tag for p in self.patterns)}
        for scene in set(self.scenes.tolist()):
            out[scene] = frozenset(p.tag for p, s in zip(self.patterns, self.scenes, strict=True) if s == scene)
        return out

    @property
    def usable(self) -> bool:
        """Whether untagged speech can move: the database has speaking patterns."""
        return "speaking" in self.tags

    def _choose_scene(self, motions: set[str | None]) -> int:
        """The scene the head moves in: of those with patterns for all ``motions`` (tags), else for
        most of them, the one with the most speaking frames (where the most material is)."""

        def score(scene: int) -> tuple[int, int]:
            mine = [p for p, s in zip(self.patterns, self.scenes, strict=True) if s == scene]
            have = {p.tag for p in mine}
            usable = sum(m in KINDS and pattern_kind(m, have) is not None for m in motions)
            return usable, sum(len(p) for p in mine if p.tag == "speaking")

        return max(sorted(set(self.scenes.tolist())), key=score)

    def expect(self, motions: Collection[str | None]) -> None:
        """Say which motion tags the coming plans use (a whole text's), so the scene the head moves
        in has patterns for them all where one has; only before the first plan."""
        if self._scene is None:
            self._scene = self._choose_scene(set(motions) | {None})

    def plan(
        self,
        spans: Sequence[tuple[str | None, int]],
        expressions: Sequence[str | None] | None = None,
        fixed: Sequence[tuple[str, int] | None] | None = None,
    ) -> Backdrop:
        """The backdrop of the ``spans`` ``(motion tag, frames)`` of the next plan, continuing from the
        last frame of the one before, in one scene (:mod:`talkinghead.vision.scenes`), of recordings
        with the ``expressions`` the mouths show over each span where it has them; a span ``fixed`` to
        ``(utterance, recording frame)`` shows that recording from there where a pattern holds it (the
        head of the smile pattern the mouths show). A tag whose kind the scene lacks raises
        :class:`InputError` naming the tags it has."""
        self.expect({m for m, _ in spans})
        scene_tags = self.tags
        everywhere = {p.tag for p in self.patterns}
        for m in {m for m, _ in spans if m in KINDS}:
            if pattern_kind(m, scene_tags) is None and pattern_kind(m, everywhere) is not None:
                raise InputError(f"head motion {m!r}: its patterns are in recordings of another scene (other "
                                 "clothes, light or place) than the ones this head moves in, which have: "
                                 f"{', '.join(sorted(scene_tags))}; tag the text with those")  # fmt: skip
        index = np.flatnonzero(self.scenes == self._scene)
        mine = [self.patterns[i] for i in index]
        carried, self._carry = self._carry, None
        fixed_rows = [None if f is None or f[0] not in self.rows else (f[0], f[1] - int(self.rows[f[0]][2]))
                for f in (fixed or [None] * len(spans))]  # fmt: skip
        if carried is not None and spans and spans[0][1] >= carried.frames + 2 and fixed_rows[0] is None:
            spans = [(spans[0][0], spans[0][1] - carried.frames), *spans[1:]]
            last: Still | None = still_frame(self.patterns, self.rows, carried, carried.frames - 1, self.eyes)
        else:
            carried, last = None, self._last
        before = None if last is None else motion_state(last.pose, last.speed, last.accel)
        chosen = select_patterns(mine, spans, before, expressions, fixed_rows, self.speaker.fps, self.eyes,
                                 None if last is None else last.came)  # fmt: skip
        windows = [replace(w, pattern=int(index[w.pattern])) for w in chosen]
        if carried is not None:  # shown on from the frame before, so no join into it, and all of it
            backdrop = plan_backdrop(self.patterns, [carried, *windows], self.rows, self.speaker.fps, self.schedule,
                                     hold=carried.frames, eyes=self.eyes)  # fmt: skip
        else:
            backdrop = plan_backdrop(self.patterns, windows, self.rows, self.speaker.fps, self.schedule, last,
                                     eyes=self.eyes)  # fmt: skip
        self._last = backdrop.last
        return backdrop

    def continue_from(self, backdrop: Backdrop, frame: int, carry: int = 0) -> None:
        """Continue from output ``frame`` of ``backdrop`` (the last one shown of a plan left there, as a
        live stream leaves one at an interrupt) instead of its end; within a join's morph the end of
        the morph the picture is nearer stands in (its frame before up to ``α`` ½, its frame after
        from there: the next join starts at most half the morph off; the window's own frame at that
        time could be the whole step away while the morph has barely begun). The frame is taken from
        the pieces decoded last when it is in one (a live stream stops inside what it has just
        shown), else read from the database when a join needs it.

        ``carry``: the next plan first shows that many more recorded frames of the pattern shown
        there, where it has them (and the plan is longer by two), and joins its own windows after
        them: its first frames need no flow, the slowest part of a join, so a live utterance starts
        a fifth of a second sooner, and the join is made while they are shown."""
        frame = int(np.clip(frame, 0, backdrop.frame_count - 1))
        i = int(np.searchsorted(backdrop.starts, frame, side="right")) - 1
        w = backdrop.windows[i]
        k = min(frame - backdrop.starts[i], w.frames - 1)
        self._streaming = True
        in_morph = backdrop.nearer_end(frame)
        self._last = still = in_morph or still_frame(self.patterns, self.rows, w, k, self.eyes)
        frame_shown = self._decoded_frames(still.utterance, still.row, 1)
        self._shown = None if frame_shown is None else (still.key, frame_shown)
        p = self.patterns[w.pattern]
        left = p.start + len(p) - (still.row + 1)  # recorded frames of the pattern after the one shown
        self._carry = None
        if carry > 0 and in_morph is None and left >= min(carry, CARRY_LEAST):
            self._carry = Window(w.pattern, w.utterance, still.row + 1, min(carry, left))

    def _decoded_frames(self, utterance: str, first: int, count: int) -> Background | None:
        """``count`` frames of ``utterance`` from row ``first`` where one piece decoded last holds them."""
        for u, row, bg in list(self._decoded):
            if u == utterance and row <= first and first + count <= row + len(bg):
                return frames_of(bg, first - row, first - row + count)
        return None

    def resting(self, frames: int) -> Backdrop:
        """The backdrop of ``frames`` frames of the speaker not speaking: listening patterns where the
        database has them, else idle ones, else speaking ones (:data:`RESTING`)."""
        kind = next((k for k in RESTING if k in self.tags), None)
        if kind is None:
            raise InputError(f"{self.speaker.path}: the speaker database has no listening, idle or speaking "
                             "head-motion patterns; rebuild it from recordings with head motion")  # fmt: skip
        return self.plan([(RESTING[kind], frames)])

    def pieces(
        self, backdrop: Backdrop, face: Callable[[Background], tuple[slice, slice] | None]
    ) -> Iterator[tuple[Background, JoinQuality | None]]:
        """The pieces that show ``backdrop`` (:func:`backdrop_pieces`), continuing from the last frame
        shown; ``face(frame)`` the face box the joins' quality is measured on. Once the track has
        been stopped part-way (a live stream), the last :data:`DECODED_KEPT` recorded pieces are kept
        for :meth:`continue_from` (a video made in one go keeps none: its frames may be large)."""
        piece = None
        for piece, quality, row in backdrop_pieces(
            self.speaker, backdrop, self._shown, face, self._decoded_frames, self.flow
        ):
            if row is not None and self._streaming:
                self._decoded.append((piece.utterance, row, piece))
            yield piece, quality
        if piece is not None:
            self._shown = backdrop.last.key, one_frame(piece, len(piece) - 1)
