"""The moving background of a plan: selected head-motion windows joined by transitions (thesis sec. 4.2).

:func:`plan_backdrop` lays the windows :func:`~talkinghead.synthesis.headmotion.select_patterns` chose
end to end over a plan's output frames and decides each join (:class:`Join`): where one window ends
and the next begins, the last ``k`` frames of the one (``lead``, 0 to :data:`LEAD_MOST`) and the first
``n`` of the next are replaced by ``k + n`` frames morphed from the earlier window's frame ``a`` (shown
last before the morph) into the next window's frame ``n`` (frame ``b``), so the plan keeps its length
and both ends of a morph are recorded frames. A morph moves the head along the straight line from
``a``'s pose to ``b``'s; where the head moves across that line at one end, the speed it had across it
is lost at once, so ``k`` and ``n`` (together 1 to 12 frames) are the shortest whose planned change of
speed (:func:`jerk`) is near the least (:func:`_smoothest`): ``a`` and ``b`` are frames whose speeds
point along the line between them. A window that starts a few frames after the one before in the same
recording is moved back to go on from it (:func:`continued`): the recording plays on, with no join.
A window of one frame is joined by a cut (the graceful end of a
span shorter than any transition); a plan's first join starts at its first frame (the frames before
may be shown already). ``α`` follows :func:`~talkinghead.synthesis.transition.alpha_schedule`; for the
Hermite schedule (the default) the pose is taken along the direction from ``a`` to ``b``, with the two
frames' speeds along it as the slopes, so the head keeps its speed through the join. The pose of a
morphed frame, at which the mouth is pasted, is ``a``'s moved by ``α`` toward ``b``'s.

:func:`backdrop_pieces` then decodes the windows and morphs the joins into
:class:`~talkinghead.synthesis.render.Background` pieces in output order, with each join's local
consistency error and PSNR on the face (:class:`JoinQuality`, Eq. 4.22, 4.25).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.eyes import eyes_open
from talkinghead.synthesis.headmotion import Pattern, Window
from talkinghead.synthesis.join_speed import BLOCKS, recorded_speed_change
from talkinghead.synthesis.render import Background, load_background, read_background
from talkinghead.synthesis.transition import (
    SCHEDULES,
    TRANSITION_MOST,
    alpha_schedule,
    local_consistency_error,
    morph_frames,
    optical_flow,
    psnr,
    warped_onto,
)
from talkinghead.vision.motion import pose_distance


@dataclass(frozen=True)
class Still:
    """One recorded background frame in a backdrop: ``row`` of ``utterance``'s background rows, its
    pose, speed and acceleration in motion units (:func:`~talkinghead.vision.motion.pose_units`), its
    raw pose ``raw`` (``rx ry rz tx ty tz``) for pasting, ``came``, the speed from the frame before
    it in its pattern (its own speed at a pattern's first frame), and ``eyes``, how far its eyes are
    open against the speaker's typical frame
    (:func:`~talkinghead.synthesis.eyes.eyes_against_typical`; NaN: not known)."""

    utterance: str
    row: int
    pose: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    raw: np.ndarray
    came: np.ndarray
    eyes: float = float("nan")

    @property
    def key(self) -> tuple[str, int]:
        return self.utterance, self.row


@dataclass(frozen=True)
class Join:
    """The transition into a window: ``frames`` morphed output frames from output frame ``at`` on,
    the first ``lead`` of them in place of the last frames of the window before, from ``before`` (the
    frame shown just before) into ``after`` (shown just after), with ``alpha`` per morphed frame and
    the pose distance (Eq. 4.1) it crosses."""

    at: int
    frames: int
    before: Still
    after: Still
    alpha: np.ndarray
    pose_step: float
    lead: int = 0


@dataclass(frozen=True)
class JoinQuality:
    """How well a join's flow holds on the face: mean local consistency error (px, Eq. 4.22) and PSNR
    of ``before`` warped onto ``after``'s pixels against ``after`` (dB, Eq. 4.25)."""

    at: int
    lce: float
    psnr: float


@dataclass(frozen=True, eq=False)
class Backdrop:
    """The background of a plan: ``windows`` from output frames ``starts``, the ``joins`` into them
    (None where a window follows by a cut, or starts the video), ``poses`` (n, 6) raw per output frame,
    and ``last``, the frame the next plan continues from."""

    windows: tuple[Window, ...]
    tags: tuple[str, ...]
    starts: tuple[int, ...]
    joins: tuple[Join | None, ...]
    poses: np.ndarray
    schedule: str
    last: Still

    @property
    def frame_count(self) -> int:
        return len(self.poses)

    def morphed(self, i: int) -> bool:
        """Whether output frame ``i`` is a join's morphed frame (not a recorded one)."""
        return "transition" in self.describe(i)

    def nearer_end(self, i: int) -> Still | None:
        """The end of the morph output frame ``i`` is in that its picture is nearer: the frame before
        while ``α`` < ½, else the frame after (None: ``i`` is a recorded frame)."""
        for j in self.joins:
            if j is not None and j.at <= i < j.at + j.frames:
                return j.before if j.alpha[i - j.at] < 0.5 else j.after
        return None

    def describe(self, i: int, first_window: int = 0) -> dict[str, object]:
        """What output frame ``i`` shows, for the timeline: its window (numbered from ``first_window``)
        and recorded frame, or its join."""
        k = int(np.searchsorted(self.starts, i, side="right")) - 1
        if k + 1 < len(self.joins) and (ahead := self.joins[k + 1]) is not None and i >= ahead.at:
            k += 1  # the morph into the next window, begun before it
        w, j, tag, start = self.windows[k], self.joins[k], self.tags[k], self.starts[k]
        k += first_window
        if j is not None and i < j.at + j.frames:
            return {"window": k, "transition": [j.before.utterance, j.before.row, j.after.utterance,
                                                j.after.row], "alpha": round(float(j.alpha[i - j.at]), 4)}  # fmt: skip
        return {"window": k, "pattern": w.pattern, "tag": tag, "utterance": w.utterance,
                "background_frame": w.first + i - start}  # fmt: skip


def still_frame(
    patterns: Sequence[Pattern], rows: dict, w: Window, k: int, eyes: dict[str, np.ndarray] | None = None
) -> Still:
    """Frame ``k`` of window ``w`` as a :class:`Still` (``eyes``:
    :func:`~talkinghead.synthesis.eyes.eyes_against_typical` of the
    database); a frame of a window moved back before its pattern's start (:func:`continued`) has the
    motion of the pattern's first frame, a few frames on."""
    p = patterns[w.pattern]
    o = min(max(w.first - p.start + k, 0), len(p) - 1)
    raw = rows[w.utterance][0][w.first + k]
    came = p.speed[o - 1] if o > 0 else p.speed[o]
    pose, speed, accel = p.pose[o], p.speed[o], p.accel[o]
    seen = float("nan") if eyes is None else float(eyes[w.utterance][w.first + k])
    return Still(w.utterance, w.first + k, pose, speed, accel, np.asarray(raw, np.float64), came, seen)


def join_alpha(a: Still, b: Still, frames: int, fps: float, schedule: str) -> np.ndarray:
    """``α`` of the ``frames`` morphed frames from ``a`` to ``b`` (:func:`alpha_schedule`); for Hermite
    the pose along ``a → b`` with the speeds along it as slopes (per the join's duration)."""
    d = b.pose - a.pose
    length = float(np.linalg.norm(d))
    if schedule != "hermite" or length < 1e-9:
        return alpha_schedule(frames, "linear" if schedule == "hermite" else schedule)
    u = d / length
    span = (frames + 1) / fps
    return alpha_schedule(frames, "hermite", y0=0.0, y1=length,
                          t0=float(a.speed @ u) * span, t1=float(b.speed @ u) * span)  # fmt: skip


JERK_SLACK = 0.15
"""A join may give up this share of the least change of speed to be shorter."""
LEAD_MOST = 6
"""The most frames a join may begin before its window (in place of the last frames of the one
before), a quarter of a second at 25 fps."""


def jerk(a: Still, b: Still, alpha: np.ndarray, fps: float) -> np.ndarray:
    """``(2,)`` the largest frame-to-frame change of the head's rotation and translation speed (Eq.
    4.1 units per second, per frame) from the speed it came into ``a`` with, through the morph at
    ``alpha`` from ``a`` to ``b``, into ``b``'s speed."""
    path = np.vstack([a.pose, a.pose + alpha[:, None] * (b.pose - a.pose), b.pose])
    change = np.diff(np.vstack([a.came, np.diff(path, axis=0) * fps, b.speed]), axis=0)
    return np.array([np.linalg.norm(change[:, k], axis=1).max() for k in BLOCKS])


def _smoothest(ends: Sequence[Still], window: Sequence[Still], fps: float, bound: np.ndarray) -> tuple[int, int]:
    """The join's ``(lead, n)``: it morphs from ``ends[lead]`` (``ends``: the frames the join may begin
    after, the last shown first) into ``window[n]`` (``window``: the next window's first frames, less
    its last; at least two) over ``lead + n`` frames, 1 to
    :data:`~talkinghead.synthesis.transition.TRANSITION_MOST`, as the head's speed changes least
    with Hermite α (:func:`jerk`, rotation and translation each against its ``bound``, the recorded
    patterns' :data:`~talkinghead.synthesis.join_speed.JOLT_PERCENTILE`): both ends move with
    their recordings, and the morph moves the head along one line, so where it starts and ends
    decides how much of the head's speed is lost across that line. The shortest of those within :data:`JERK_SLACK` of the least (the head's
    small movements stop while it morphs). Only frames with open eyes
    (:data:`~talkinghead.synthesis.eyes.EYES_OPEN`) where there are such pairs. Every schedule gets
    this join, so schedules differ in α alone."""
    pairs = [(lead, n) for lead in range(len(ends)) for n in range(1, min(len(window) - 1, TRANSITION_MOST - lead) + 1)]
    open_eyes = [(lead, n) for lead, n in pairs if eyes_open(ends[lead].eyes) and eyes_open(window[n].eyes)]
    scored = [(float(np.max(jerk(ends[lead], window[n], join_alpha(ends[lead], window[n], lead + n, fps, "hermite"),
                                 fps) / bound)), lead + n, lead, n) for lead, n in (open_eyes or pairs)]  # fmt: skip
    least = min(s[0] for s in scored)
    _, _, lead, n = min((frames, score, lead, n) for score, frames, lead, n in scored
                        if score <= least * (1.0 + JERK_SLACK) + 1e-9)  # fmt: skip
    return lead, n


CONTINUE_MOST = LEAD_MOST
"""The most recorded frames between two windows of one recording over which the second is moved back to
go on from the first: the recording plays on instead of a morph between two of its own frames."""


def _continues(before: Window, w: Window) -> bool:
    return w.utterance == before.utterance and w.first == before.first + before.frames


def continued(windows: Sequence[Window]) -> list[Window]:
    """``windows`` with each that starts at most :data:`CONTINUE_MOST` frames after the one before ends,
    in the same recording, moved back to start where it ends: the recording goes on from one to the
    other as recorded (a morph between two frames of one recording a few frames apart is a dissolve
    of the head's own motion, with its speed lost across the morph's line). Only forward: a window that
    starts on frames the one before showed is joined as it is, and so is one too short to keep its
    last :data:`LEAD_MOST` frames (where the next join may begin) inside its pattern once moved."""
    out = list(windows[:1])
    for w in windows[1:]:
        end = out[-1].first + out[-1].frames
        gap = w.first - end
        if w.utterance == out[-1].utterance and 0 < gap <= CONTINUE_MOST and w.frames > LEAD_MOST + gap:
            w = replace(w, first=end)
        out.append(w)
    return out


def plan_backdrop(
    patterns: Sequence[Pattern],
    windows: Sequence[Window],
    rows: dict[str, tuple[np.ndarray, np.ndarray, int]],
    fps: float,
    schedule: str = "hermite",
    before: Still | None = None,
    hold: int = 2,
    eyes: dict[str, np.ndarray] | None = None,
) -> Backdrop:
    """The :class:`Backdrop` of ``windows`` (consecutive, as selected) of ``patterns``; ``rows`` the
    database's :meth:`~talkinghead.database.store.Speaker.background_rows`; ``before``: the frame shown
    just before (the previous plan's :attr:`Backdrop.last`), joined into the first window; ``hold``:
    the first window's frames shown before the join out of it may begin (a carried window's all);
    ``eyes``: :func:`~talkinghead.synthesis.eyes.eyes_against_typical` of the database (None: not
    known)."""
    if schedule not in SCHEDULES:
        raise InputError(f"transition schedule {schedule!r}: give one of {', '.join(SCHEDULES)}")
    if not windows:
        raise InputError("head motion: no windows to show; a plan needs at least one frame")
    windows = continued(windows)
    bound = recorded_speed_change([p.speed for p in patterns])
    bound = np.where(np.isfinite(bound) & (bound > 0), bound, 1.0)  # patterns without motion: unscaled
    starts, joins = [], []
    poses = np.vstack([rows[w.utterance][0][w.first : w.first + w.frames] for w in windows]).astype(float)
    at = 0
    ends = [] if before is None else [before]  # the frames a join may begin after, the last shown first
    for i, w in enumerate(windows):
        join = None
        goes_on = i > 0 and _continues(windows[i - 1], w)
        if ends and w.frames > 1 and not goes_on:
            step = float(pose_distance(ends[0].pose, still_frame(patterns, rows, w, 0).pose))
            reach = min(w.frames, TRANSITION_MOST + 1)  # the frames a join may morph into
            lead, n = _smoothest(ends, [still_frame(patterns, rows, w, k, eyes) for k in range(reach)], fps, bound)
            a, b = ends[lead], still_frame(patterns, rows, w, n, eyes)
            join = Join(at - lead, lead + n, a, b, join_alpha(a, b, lead + n, fps, schedule), step, lead)
            poses[join.at : join.at + join.frames] = a.raw + join.alpha[:, None] * (b.raw - a.raw)
        starts.append(at)
        joins.append(join)
        at += w.frames
        # the next join may begin up to LEAD_MOST frames early, after two frames of this window shown
        shown = w.frames - (0 if join is None else join.frames - join.lead)
        leads = range(max(0, min(LEAD_MOST, shown - (hold if i == 0 else 2))) + 1)
        ends = [still_frame(patterns, rows, w, w.frames - 1 - k, eyes) for k in leads]
    return Backdrop(tuple(windows), tuple(patterns[w.pattern].tag for w in windows), tuple(starts),
                    tuple(joins), poses, schedule, ends[0])  # fmt: skip


# --------------------------------------------------------------------------------------------------
# decoding and morphing


def one_frame(bg: Background, j: int) -> Background:
    """Frame ``j`` of ``bg`` as a background of one frame."""
    return frames_of(bg, j, j + 1)


def frames_of(bg: Background, lo: int, hi: int) -> Background:
    """Frames ``lo`` to ``hi`` (excluded) of ``bg`` as a background of their own (copies, so ``bg``'s
    memory is not held by them)."""
    skin = None if bg.skin is None else bg.skin[lo:hi].copy()
    return replace(bg, frames=bg.frames[lo:hi].copy(), poses=bg.poses[lo:hi], valid=bg.valid[lo:hi], skin=skin)


FIRST_MORPHED = 1
"""Frames of a join's first morphed piece; each later piece of the join is twice as long. The first
frame of a join is then out after its two flows and one warp, not after all its frames: a live
stream's speech starts on a join, and its first frame is what the listener waits for."""


def morph_pieces(
    a: Background, b: Background, join: Join, face: tuple[slice, slice] | None, flow: str = "fine"
) -> Iterator[tuple[Background, JoinQuality | None]]:
    """The morphed frames of ``join`` between the one-frame backgrounds ``a`` and ``b`` (Eq. 4.15–4.21),
    at the poses between theirs, in pieces of :data:`FIRST_MORPHED`, twice that, and so on (the
    flows are computed once; the flows and the blend in the detail ``flow`` names:
    :data:`~talkinghead.synthesis.transition.FLOWS`);
    the first comes with the join's quality on the ``face`` box of ``b`` (the whole frame when None)."""
    fa, fb = a.frames[0], b.frames[0]
    forward, backward = optical_flow(fa, fb, flow), optical_flow(fb, fa, flow)
    box = face or (slice(None), slice(None))
    lce = float(np.mean(local_consistency_error(forward, backward)[box]))
    quality: JoinQuality | None = JoinQuality(join.at, lce, psnr(warped_onto(fb, fa, backward)[box], fb[box]))
    valid = bool(a.valid[0] and b.valid[0])
    skin = None if a.skin is None or b.skin is None else np.minimum(a.skin, b.skin)
    lo, size = 0, FIRST_MORPHED
    while lo < len(join.alpha):
        alpha = join.alpha[lo : lo + size]
        frames = np.stack([morph_frames(fa, fb, float(t), forward, backward, flow) for t in alpha])
        poses = a.poses[0] + alpha[:, None] * (b.poses[0] - a.poses[0])
        piece = replace(b, utterance=f"{a.utterance}>{b.utterance}", frames=frames, poses=poses,
                        valid=np.full(len(frames), valid),
                        skin=None if skin is None else np.repeat(skin, len(frames), 0))  # fmt: skip
        yield piece, quality
        quality = None
        lo, size = lo + len(alpha), 2 * size


def backdrop_pieces(
    speaker: Speaker,
    backdrop: Backdrop,
    before: tuple[tuple[str, int], Background] | None,
    face: Callable[[Background], tuple[slice, slice] | None],
    decoded: Callable[[str, int, int], Background | None] = lambda utterance, first, count: None,
    flow: str = "fine",
) -> Iterator[tuple[Background, JoinQuality | None, int | None]]:
    """The backgrounds that show ``backdrop`` in output order, each shown frame by frame once: per
    window, its join's morphed frames (:func:`morph_pieces`, the first with the join's quality) and
    then its recorded frames, less the last :attr:`Join.lead` that the next join's morph shows in
    their place; with each, the window's background row its first frame is (None: morphed).
    ``before``: the key (:attr:`Still.key`) and one-frame background of the frame shown before the
    plan (the previous plan's last); the first join's frame is read from the database when it is
    another one. ``face(frame)``: the face box in the one-frame background a join morphs into. That
    frame is decoded first, and the rest of its window after the morph, from the same decoding
    (:func:`~talkinghead.synthesis.render.read_background`): a join's first frames come before the
    window's decoding, and the video is decoded from its keyframe once.
    ``decoded(utterance, first, count)``: those frames where they were decoded already
    (None: read them). ``flow``: the joins' optical-flow detail (:func:`morph_pieces`)."""
    last = before
    ahead = (*backdrop.joins[1:], None)
    for w, join, after in zip(backdrop.windows, backdrop.joins, ahead, strict=True):
        skip = 0 if join is None else join.frames - join.lead  # the frames its join shows in its place
        cut = 0 if after is None else after.lead  # the frames the next join shows in its place
        first, count = w.first + skip, w.frames - skip - cut
        cached, reading = decoded(w.utterance, first, count), None
        if join is not None and join.frames > 0:
            if last is None or last[0] != join.before.key:
                last = (
                    join.before.key,
                    load_background(speaker, join.before.utterance, join.before.row, 1),
                )
            if cached is not None:
                into = one_frame(cached, 0)
            else:
                reading = read_background(speaker, w.utterance, first, count)
                into = next(reading)
            for morphed, quality in morph_pieces(last[1], into, join, face(into), flow):
                yield morphed, quality, None
        if cached is not None:
            piece = cached
        elif reading is not None:
            piece = next(reading, into)  # a one-frame window is its first frame
            reading.close()
        else:
            piece = load_background(speaker, w.utterance, first, count)
        if len(piece) != count:
            raise InputError(f"{w.utterance}: its video holds fewer frames than its background rows; rebuild")
        yield piece, None, first
        last = (w.utterance, first + count - 1), one_frame(piece, len(piece) - 1)
