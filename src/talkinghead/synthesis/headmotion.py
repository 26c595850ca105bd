"""Selection of head-motion patterns for a background sequence (thesis sec. 4.2.1, Fig. 4.3).

The input is a list of spans, each a head-motion tag of Table 4.1 (``strong``: speaking patterns,
``medium``: listening, ``idle``, ``nod``, ``shake``; None: speech without a tag, which moves as
speaking) and a length in frames. Every pattern of a span's kind offers windows of the span's length
(moved over it in steps of :data:`WINDOW_STEP` frames); consecutive windows cost the pose and motion
difference between the last frame of one and the first of the next (Eq. 4.14), plus the speed their
join would lose across the line between the two poses (a morph moves the head along that line only:
:func:`_speed_across`), plus the change of speed the join's Hermite morph would show beyond what the
recorded patterns show (:class:`_Jolts`: a window that begins or ends inside a fast movement cannot
be joined in the frames a morph has without a jolt), and Viterbi finds the cheapest path from the
database's ``start`` patterns (or the frame shown last) to its ``end`` patterns (when it has them). A
long span is covered by several windows in a row (:data:`PIECE_PERCENTILE`); a pattern follows itself
only where its next window continues the last, and a window shown once is not shown again while
another can take its place (a replayed movement is seen as a loop).

Poses, speeds and accelerations are those of :mod:`talkinghead.analysis.patterns` (degrees and
hundredths of the camera distance, per second and per second²). The windows are laid out and joined
by :mod:`talkinghead.synthesis.backdrop`.
"""

from __future__ import annotations

import functools
from collections import Counter
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist

from talkinghead.database.layout import PATTERN_SCENE
from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.eyes import eyes_open
from talkinghead.synthesis.join_speed import join_speed_change, recorded_speed_change
from talkinghead.synthesis.transition import TRANSITION_MOST
from talkinghead.vision.motion import motion, pose_units

KINDS: dict[str | None, tuple[str, ...]] = {
    None: ("speaking",), "strong": ("speaking",), "medium": ("listening", "idle"), "idle": ("idle", "listening"),
    "nod": ("nod",), "shake": ("shake",),
}  # fmt: skip
"""The pattern tags each span's motion tag selects from (Table 4.1), the first the database has (and the
next where it has few of those, :func:`pattern_kinds`): a head that listens and one at rest both move
without speech, and a database may hold only one of them."""
PIECE_PERCENTILE = 75
"""A long span is cut into pieces no longer than this percentile of its kind's pattern lengths: cut at
the longest pattern, only that one pattern could show them, again and again."""
FEW_PATTERNS = 3
"""A span's first pattern kind with fewer patterns than this is shown together with the next kind of
its list (:func:`pattern_kinds`)."""
REPLAY_ROUNDS = 4
"""Rounds of selection that move a window shown twice in one call to another candidate."""
WINDOW_STEP = 5
"""Frames between the starts of a pattern's candidate windows."""
W_RT = 1.0
"""``w_rt`` of Eq. 4.14: a degree weighs like a hundredth of the camera distance."""
W_V = 0.04
"""``w_v`` of Eq. 4.14, seconds: a speed difference of 25 units/s weighs like one unit of pose."""
W_A = 0.0016
"""``w_a`` of Eq. 4.14, seconds²."""
W_ACROSS = 1.0
"""Weight of the speed a join loses across its line (:func:`_speed_across`), as of a speed difference
(which it is: the head's speed changes by that much at once)."""
ACROSS_EPS = 0.5
"""Pose distance (Eq. 4.1 units) that softens the line between two poses in :func:`_speed_across`: for
poses much nearer than this the line has no direction, and all of the speed counts as lost."""
W_JERK = 4.0
"""Weight of the change of speed a join's morph would show beyond what the recorded patterns show
(:class:`_Jolts`; per deg/s, or hundredth of the distance per second, per frame over their
:data:`~talkinghead.synthesis.join_speed.JOLT_PERCENTILE`): a join into or out of a fast movement
cannot keep the head's speed in the frames a morph has, and is seen as a jolt."""
EXPRESSION_MISMATCH = 50.0
"""What a window recorded with another expression than the mouths show costs more (Eq. 4.14 units:
fifty degrees of pose): it is chosen only where no pattern of the right expression can show the span."""


@dataclass(frozen=True)
class Pattern:
    """One stored pattern with its frames' pose, speed and acceleration ``(n, 6)``."""

    tag: str
    utterance: str
    start: int
    pose: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    scene: int = -1  # the scene of its recording (vision.scenes); -1: not labelled (an older build)
    expression: str = ""  # the expression most of its frames show ("": not known)

    def __len__(self) -> int:
        return len(self.pose)

    def state(self, k: int) -> np.ndarray:
        """``(18,)`` pose, speed and acceleration of frame ``k``, weighted for Eq. 4.14."""
        return self.states[k]

    @functools.cached_property
    def states(self) -> np.ndarray:
        """``(n, 18)`` :meth:`state` of every frame (computed once)."""
        return motion_state(self.pose, self.speed, self.accel)


@dataclass(frozen=True)
class Window:
    """``frames`` background frames of ``utterance`` from ``first`` on, out of pattern ``pattern``."""

    pattern: int
    utterance: str
    first: int
    frames: int


def motion_state(pose: np.ndarray, speed: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """``(18,)`` a frame's pose, speed and acceleration weighted for Eq. 4.14 (``(n, 18)`` of ``n``
    frames')."""
    return np.concatenate([pose, W_V * speed, W_A * accel], axis=-1)


def camera_distance(rows: dict[str, tuple[np.ndarray, np.ndarray, int]]) -> float | None:
    """The speaker's median distance to the camera (``tz``) over the valid rows of
    :meth:`~talkinghead.database.store.Speaker.background_rows`, the unit of :func:`pose_units`
    (None without a valid row)."""
    seen = [poses[ok] for poses, ok, _ in rows.values() if ok.any()]
    return float(np.median(np.vstack(seen)[:, 5])) if seen else None


def load_patterns(speaker: Speaker) -> list[Pattern]:
    """The patterns of ``speaker``'s database with the motion of their frames."""
    t = speaker.patterns().to_pydict()
    rows = speaker.background_rows()
    scenes = t.get(PATTERN_SCENE) or [-1] * len(t["tag"])
    distance = camera_distance(rows)
    if distance is None:
        return []
    out = []
    expression = _frame_expressions(speaker)
    for tag, u, a, b, scene in zip(t["tag"], t["utterance"], t["start"], t["end"], scenes, strict=True):
        p = pose_units(rows[u][0][a:b], distance)
        if len(p) < 2 or not np.isfinite(p).all():
            continue
        v, acc = motion(p, speaker.fps)
        shown = expression(u, rows[u][2] + int(a), rows[u][2] + int(b))
        out.append(Pattern(tag, u, int(a), p, v, acc, int(scene), shown))
    return out


def _frame_expressions(speaker: Speaker) -> Callable[[str, int, int], str]:
    """``expression(utterance, first, stop)``: the expression most of the utterance's mouth frames
    numbered ``first`` to ``stop − 1`` show (``""`` without any)."""
    f = speaker.frames
    by_utterance = {str(u): np.flatnonzero(f.utterance == u) for u in np.unique(f.utterance)}

    def expression(u: str, first: int, stop: int) -> str:
        rows = by_utterance.get(u, np.zeros(0, np.int64))
        labels = f.expression[rows[(f.frame[rows] >= first) & (f.frame[rows] < stop)]].astype(str)
        if not len(labels):
            return ""
        names, counts = np.unique(labels, return_counts=True)
        return str(names[int(np.argmax(counts))])

    return expression


def motion_spans(labels: Sequence[str | None], breaks: Sequence[int] = ()) -> list[tuple[str | None, int]]:
    """``(motion tag, frames)`` spans of per-frame motion ``labels``: runs of one label, cut again at
    every frame index in ``breaks`` (a ``<head_motion_break/>``: a new pattern begins there)."""
    cuts = set(breaks)
    out: list[tuple[str | None, int]] = []
    for i, label in enumerate(labels):
        if out and out[-1][0] == label and i not in cuts:
            out[-1] = (label, out[-1][1] + 1)
        else:
            out.append((label, 1))
    return out


def _cost(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Eq. 4.14 between every state of ``a`` ``(I, 18)`` and of ``b`` ``(J, 18)``, :meth:`Pattern.state`:
    the pose distance of Eq. 4.1 (:func:`~talkinghead.vision.motion.pose_distance`) plus
    ``w_v·‖Δv‖ + w_a·‖Δa‖``, and :data:`W_ACROSS` times :func:`_speed_across`, as ``(I, J)``; each
    block's distances by ``cdist`` (no ``(I, J, 18)`` array: a database's thousands of candidate
    windows are joined in milliseconds)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return (W_RT * cdist(a[:, :3], b[:, :3]) + cdist(a[:, 3:6], b[:, 3:6]) + cdist(a[:, 6:12], b[:, 6:12])
            + cdist(a[:, 12:18], b[:, 12:18]) + W_ACROSS * _speed_across(a, b))  # fmt: skip


def _speed_across(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(I, J)`` the weighted speed of ``a``'s and of ``b``'s states across the line between their
    poses, summed: a join morphs the head along that line, so this much of its speed is lost at
    once at the join's two ends (all of it where the poses are one). From dot products alone (no
    ``(I, J, 6)`` array)."""
    pa, va, pb, vb = a[:, :6], a[:, 6:12], b[:, :6], b[:, 6:12]
    gap = (pa * pa).sum(1)[:, None] + (pb * pb).sum(1)[None, :] - 2.0 * pa @ pb.T + ACROSS_EPS**2
    along_a = va @ pb.T - (va * pa).sum(1)[:, None]
    along_b = (vb * pb).sum(1)[None, :] - pa @ vb.T
    across_a = (va * va).sum(1)[:, None] - along_a**2 / gap
    across_b = (vb * vb).sum(1)[None, :] - along_b**2 / gap
    return np.sqrt(np.maximum(across_a, 0.0)) + np.sqrt(np.maximum(across_b, 0.0))


JOIN_LEADS = (0, 3, 6)
"""Frames before a window's end a join may begin at, as the selection tries them (a subset of the
backdrop's 0 to :data:`~talkinghead.synthesis.backdrop.LEAD_MOST`)."""
JOIN_INTO = (3, 7, 11)
"""Frames into the next window a join may end at, as the selection tries them."""
BEAM = 8
"""The joins into each candidate window whose change of speed the selection weighs: from the
candidates before it that are cheapest by Eq. 4.14 so far (the others are not taken): a database of
thousands of windows is joined in a fraction of a second."""


@dataclass(frozen=True)
class _Jolts:
    """The change of speed joins between candidate windows would show beyond ``bound`` (rotation,
    translation; the recorded patterns' :data:`~talkinghead.synthesis.join_speed.JOLT_PERCENTILE`),
    weighted by :data:`W_JERK`, from the frames' ``states`` (all patterns' :attr:`Pattern.states`,
    concatenated) and whether their eyes are ``shut``."""

    states: np.ndarray
    shut: np.ndarray
    bound: np.ndarray
    fps: float

    def over(self, a_rows: np.ndarray | None, a_frames: int, b_rows: np.ndarray, b_frames: int,
             before: np.ndarray | None = None, came: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """``(M,)`` for the joins from the windows of ``a_frames`` frames at state rows ``a_rows`` into
        those at ``b_rows``, row by row (or from the one state ``before``, which the head came into
        at the speed ``came``, its own where not given, and where no lead can be taken): the least
        over where a join may begin (:data:`JOIN_LEADS` frames before the end, after two frames
        shown) and end (:data:`JOIN_INTO` frames in), of the pairs with open eyes at both ends where
        there are such, as the backdrop lays joins out (:mod:`talkinghead.synthesis.eyes`)."""
        s, m = self.states, len(b_rows)
        if a_rows is None:
            assert before is not None
            own = before[6:12] / W_V if came is None else np.asarray(came, np.float64)
            leaving = [(0, np.broadcast_to(before, (m, len(before))), np.broadcast_to(own, (m, 6)), np.zeros(m, bool))]
        else:
            leaving = [(lead, s[a_rows + a_frames - 1 - lead], s[a_rows + max(a_frames - 2 - lead, 0), 6:12] / W_V,
                        self.shut[a_rows + a_frames - 1 - lead])
                       for lead in JOIN_LEADS if lead <= max(a_frames - 3, 0)]  # fmt: skip
        best, best_open = np.full(m, np.inf), np.full(m, np.inf)
        for lead, a, a_came, a_shut in leaving:
            for n in sorted({min(n, max(b_frames - 2, 1)) for n in JOIN_INTO}):
                if lead + n > TRANSITION_MOST:
                    break
                b = s[b_rows + n]
                change = join_speed_change(a[:, :6], a_came, a[:, 6:12] / W_V, b[:, :6], b[:, 6:12] / W_V, self.fps,
                                           lead + n)  # fmt: skip
                over = np.maximum(change - self.bound, 0.0).sum(axis=1)
                best = np.minimum(best, over)
                best_open = np.minimum(best_open, np.where(a_shut | self.shut[b_rows + n], np.inf, over))
        return W_JERK * np.where(np.isfinite(best_open), best_open, best)


class _PairMemo:
    """Values of ``(i, j)`` candidate pairs of one join layer, each computed once (rounds of selection
    ask for mostly the same pairs): sorted keys ``i · width + j`` and their values."""

    def __init__(self, width: int):
        self.width = width
        self.keys = np.zeros(0, np.int64)
        self.values = np.zeros(0)

    def get(self, i: np.ndarray, j: np.ndarray, compute: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
        """The values of the pairs ``(i[m], j[m])``, ``compute(i, j)`` of those not known yet."""
        want = i.astype(np.int64) * self.width + j
        pos = np.searchsorted(self.keys, want)
        known = pos < len(self.keys)
        known[known] = self.keys[pos[known]] == want[known]
        new, first = np.unique(want[~known], return_index=True)
        if len(new):
            keys = np.concatenate([self.keys, new])
            values = np.concatenate([self.values, compute(i[~known][first], j[~known][first])])
            order = np.argsort(keys, kind="stable")
            self.keys, self.values = keys[order], values[order]
        return self.values[np.searchsorted(self.keys, want)]


def _with_jolts(step: np.ndarray, jolts: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """``step`` ``(I, J)`` with ``jolts(i, j)`` added to the :data:`BEAM` cheapest rows of each column,
    infinite elsewhere."""
    if step.shape[0] > BEAM:
        rows = np.argpartition(step, BEAM - 1, axis=0)[:BEAM]
    else:
        rows = np.broadcast_to(np.arange(step.shape[0])[:, None], step.shape)
    cols = np.broadcast_to(np.arange(step.shape[1])[None, :], rows.shape)
    out = np.full(step.shape, np.inf)
    picked = step[rows, cols]
    out[rows, cols] = picked + jolts(rows.ravel(), cols.ravel()).reshape(rows.shape)
    return out


def _join_model(
    patterns: Sequence[Pattern],
    pieces: Sequence[tuple[tuple[str, ...], int, int]],
    layers: Sequence[list[tuple[int, int]]],
    before: np.ndarray | None,
    came: np.ndarray | None,
    fps: float,
    eyes: dict[str, np.ndarray] | None,
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], Callable[[int], Callable], np.ndarray]:
    """What the Viterbi weighs of the candidate windows in ``layers``: the cost of entering each first
    one (Eq. 4.14 from ``before``, with its join's jolt from the speed ``came``, or from the nearest
    ``start`` pattern's last frame, which is not shown), the states of each layer's first and last frames, ``jolts(k)``: the
    jolt of joins from layer ``k − 1`` into layer ``k`` by candidate indices (:class:`_Jolts`), and
    the cost of leaving each last one for an ``end`` pattern's first frame (Eq. 4.14 and the jolt, the
    best of the :data:`BEAM` nearest: toward a forward-looking head, from which the next plan goes on;
    0 without end patterns). ``eyes``: :func:`~talkinghead.synthesis.eyes.eyes_against_typical`
    (None: not known)."""
    states = np.concatenate([p.states for p in patterns])
    shut = np.concatenate([~eyes_open(eyes[p.utterance][p.start : p.start + len(p)]) if eyes and p.utterance in eyes
                           else np.zeros(len(p), bool) for p in patterns])  # fmt: skip
    model = _Jolts(states, shut, recorded_speed_change([p.speed for p in patterns]), fps)
    offsets = np.cumsum([0] + [len(p) for p in patterns[:-1]])
    rows = [offsets[np.array([i for i, _ in c])] + np.array([o for _, o in c]) for c in layers]
    frames = [f for _, f, _ in pieces]
    first = [states[r] for r in rows]
    last = [states[r + f - 1] for r, f in zip(rows, frames, strict=True)]

    memos = [_PairMemo(len(r)) for r in rows]

    def jolts(k: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        def of(i: np.ndarray, j: np.ndarray) -> np.ndarray:
            return model.over(rows[k - 1][i], frames[k - 1], rows[k][j], frames[k])

        return lambda i, j: memos[k].get(i, j, of)

    if before is not None:
        entry = _cost(before[None], first[0])[0] + model.over(None, 1, rows[0], frames[0], before, came)
    else:
        starts = [p.state(len(p) - 1) for p in patterns if p.tag == "start"]
        entry = _cost(np.stack(starts), first[0]).min(axis=0) if starts else np.zeros(len(layers[0]))
    ends = np.array([o for o, p in zip(offsets, patterns, strict=True) if p.tag == "end"], np.int64)
    if not len(ends):
        return entry, first, last, jolts, np.zeros(len(layers[-1]))
    shortest = min(len(p) for p in patterns if p.tag == "end")
    to_end = _with_jolts(_cost(states[ends], last[-1]),
                         lambda e, i: model.over(rows[-1][i], frames[-1], ends[e], shortest))  # fmt: skip
    return entry, first, last, jolts, to_end.min(axis=0)


def _replay(before: list[tuple[int, int]], frames: int, after: list[tuple[int, int]]) -> np.ndarray:
    """``(I, J)`` infinite where window ``j`` shows again frames of the pattern window ``i`` came from
    without continuing it (a replayed movement is seen as a loop), else 0."""
    pa, oa = np.array(before).T
    pb, ob = np.array(after).T
    same = (pa[:, None] == pb[None, :]) & (ob[None, :] != oa[:, None] + frames)
    return np.where(same, np.inf, 0.0)


def _candidates(patterns: Sequence[Pattern], kinds: Collection[str], frames: int) -> list[tuple[int, int]]:
    """``(pattern, first)`` of every window of ``frames`` frames in the patterns of ``kinds``."""
    return [(i, o) for i, p in enumerate(patterns) if p.tag in kinds and len(p) >= frames
            for o in range(0, len(p) - frames + 1, WINDOW_STEP)]  # fmt: skip


def pattern_kind(motion_tag: str | None, have: Collection[str]) -> str | None:
    """The pattern tag ``motion_tag`` selects among the tags a database ``have``s (:data:`KINDS`),
    None when it has none of them."""
    return next((k for k in KINDS[motion_tag] if k in have), None)


def pattern_kinds(motion_tag: str | None, patterns: Sequence[Pattern]) -> tuple[str, ...]:
    """The pattern tags a span of ``motion_tag`` is shown with: the first of :data:`KINDS` the
    ``patterns`` hold, and the next ones too while those so far hold fewer than :data:`FEW_PATTERNS`
    (one recorded stretch of listening would play again and again; the head at rest moves alike)."""
    counts = Counter(p.tag for p in patterns)
    out: list[str] = []
    for k in KINDS[motion_tag]:
        if counts[k] and sum(counts[x] for x in out) < FEW_PATTERNS:
            out.append(k)
    return tuple(out)


def fixed_windows(patterns: Sequence[Pattern], utterance: str, first: int, frames: int) -> list[tuple[int, int]]:
    """``(pattern, offset)`` of the stored patterns (any tag) that hold ``frames`` frames of
    ``utterance`` from background row ``first`` on: the windows that show exactly those frames."""
    return [(i, first - p.start) for i, p in enumerate(patterns)
            if p.utterance == utterance and p.start <= first and first + frames <= p.start + len(p)]  # fmt: skip


def held_from(patterns: Sequence[Pattern], utterance: str, first: int, frames: int) -> int | None:
    """The least offset ``d`` from which one stored pattern holds the ``frames`` frames of ``utterance``
    from background row ``first`` on to their end (:func:`fixed_windows` of the last ``frames − d``), or
    None when none holds even the last: the part of a smile pattern that can show its own head."""
    held = [max(0, p.start - first) for p in patterns
            if p.utterance == utterance and p.start < first + frames <= p.start + len(p)]  # fmt: skip
    return min(held) if held else None


def _held_tails(
    patterns: Sequence[Pattern],
    spans: Sequence[tuple[str | None, int]],
    expressions: Sequence[str | None] | None,
    fixed: Sequence[tuple[str, int] | None],
) -> tuple[list[tuple[str | None, int]], list[str | None] | None, list[tuple[str, int] | None]]:
    """``spans`` (with their ``expressions`` and ``fixed`` frames) with each fixed span whose end alone
    a stored pattern holds cut where that part begins (:func:`held_from`): the rest shows its recorded
    frames, the part before too where another pattern holds it (else it moves as any span)."""
    out_spans, out_expr, out_fixed = [], [], []
    for k, (span, shown) in enumerate(zip(spans, fixed, strict=True)):
        e = None if expressions is None else expressions[k]
        d = None if shown is None else held_from(patterns, shown[0], shown[1], span[1])
        if d:
            out_spans += [(span[0], d), (span[0], span[1] - d)]
            out_expr += [e, e]
            out_fixed += [shown, (shown[0], shown[1] + d)]
        else:
            out_spans.append(span)
            out_expr.append(e)
            out_fixed.append(shown)
    return out_spans, None if expressions is None else out_expr, out_fixed


def _pieces(
    patterns: Sequence[Pattern], spans: Sequence[tuple[str | None, int]], whole: Collection[int] = ()
) -> list[tuple[tuple[str, ...], int, int]]:
    """The spans as ``(pattern tags, frames, span)`` pieces no longer than the :data:`PIECE_PERCENTILE`
    length of the tags' patterns, so that several patterns can show each piece; the spans in ``whole``
    stay one piece."""
    have = sorted({p.tag for p in patterns})
    out = []
    for span, (motion_tag, frames) in enumerate(spans):
        if motion_tag not in KINDS:
            raise InputError(f"head motion {motion_tag!r}: give one of {', '.join(k for k in KINDS if k)}")
        kinds = pattern_kinds(motion_tag, patterns)
        if not kinds:
            raise InputError(f"head motion {motion_tag or 'speaking'!r}: the speaker database has no "
                             f"{' or '.join(KINDS[motion_tag])} patterns; it has {', '.join(have) or 'none'}")  # fmt: skip
        lengths = [len(p) for p in patterns if p.tag in kinds]
        longest = max(int(np.percentile(lengths, PIECE_PERCENTILE)), 1)
        if frames < 1:
            raise InputError(f"head motion {motion_tag!r}: a span of {frames} frames; give at least one")
        n = 1 if span in whole else -(-frames // longest)
        out += [(kinds, frames // n + (1 if k < frames % n else 0), span) for k in range(n)]
    return out


def select_patterns(
    patterns: Sequence[Pattern],
    spans: Sequence[tuple[str | None, int]],
    before: np.ndarray | None = None,
    expressions: Sequence[str | None] | None = None,
    fixed: Sequence[tuple[str, int] | None] | None = None,
    fps: float = 25.0,
    eyes: dict[str, np.ndarray] | None = None,
    came: np.ndarray | None = None,
) -> list[Window]:
    """The windows of ``patterns`` that show the ``spans`` ``(motion tag, frames)`` in order, chosen
    by Viterbi over Eq. 4.14 from a ``start`` pattern's last frame (or from ``before``, the
    :meth:`Pattern.state` of the frame shown just before, to continue a sequence) to an ``end``
    pattern's first. A window shown once is not shown again in the same call while another can take
    its place (up to :data:`REPLAY_ROUNDS` rounds of selection): two windows taking turns are a loop.
    ``expressions``: the expression the mouths show over each span (None: any); a window of a pattern
    recorded with another costs :data:`EXPRESSION_MISMATCH` more, so a smiling mouth is pasted on a
    face recorded smiling (its cheeks, its eyes) wherever the database has one that moves right.
    ``fixed``: per span, the recorded frames it must show where a pattern holds them, ``(utterance,
    first background row)`` (a smile pattern's own head, :func:`fixed_windows`; where a pattern holds
    only its end, from where it does: :func:`held_from`), or None. ``fps``: the frame rate the joins
    morph at; a join whose morph would change the head's speed more than the patterns do costs
    :data:`W_JERK` more (from ``before``, and between windows), its frames with open ``eyes`` where
    there are such (:func:`~talkinghead.synthesis.eyes.eyes_against_typical` by utterance and
    background row; None: not known); ``came``: the speed (motion units per second) the head came into
    ``before`` with (its own speed where not given)."""
    if fixed:
        spans, expressions, fixed = _held_tails(patterns, spans, expressions, fixed)
    held: dict[int, list[tuple[int, int]]] = {}
    for k, shown in enumerate(fixed or ()):
        mine = [] if shown is None else fixed_windows(patterns, shown[0], shown[1], spans[k][1])
        if mine:
            held[k] = mine
    pieces = _pieces(patterns, spans, set(held))
    if not pieces:
        return []
    layers = [held.get(span) or _candidates(patterns, kinds, frames) for kinds, frames, span in pieces]
    entry, first, last, jolts, exit_cost = _join_model(patterns, pieces, layers, before, came, fps, eyes)
    wanted = [None if expressions is None or span in held else expressions[span] for _, _, span in pieces]
    penalty = [np.array([0.0 if e is None or patterns[i].expression in ("", e) else EXPRESSION_MISMATCH
                         for i, _ in c]) for c, e in zip(layers, wanted, strict=True)]  # fmt: skip
    shown = [(patterns[c[0][0]].utterance, patterns[c[0][0]].start + c[0][1], f)
             for c, (_, f, span) in zip(layers, pieces, strict=True) if span in held]  # fmt: skip
    for c, (_, f, span), pen in zip(layers, pieces, penalty, strict=True):
        if shown and span not in held:
            pen[_shows_held(patterns, c, f, shown)] = np.inf
    path, _ = _viterbi(pieces, layers, entry, first, last, jolts, exit_cost, penalty)
    for _ in range(REPLAY_ROUNDS):
        shown_again = _shown_again(path, layers)
        if not shown_again:
            break
        for k, j in shown_again:
            penalty[k][j] = np.inf
        other, clean = _viterbi(pieces, layers, entry, first, last, jolts, exit_cost, penalty)
        if not clean:  # nothing else can take their places without a worse replay: keep them
            break
        path = other
    out = []
    for c, (_, frames, _), j in zip(layers, pieces, path, strict=True):
        i, o = c[j]
        out.append(Window(i, patterns[i].utterance, patterns[i].start + o, frames))
    return out


def _shows_held(
    patterns: Sequence[Pattern], candidates: list[tuple[int, int]], frames: int, held: Sequence[tuple[str, int, int]]
) -> np.ndarray:
    """Which ``candidates`` (windows of ``frames`` frames) show recorded frames a held span shows
    (``held``: utterance, first background row, frames): a smile pattern's own head shown before or
    after it too would be seen twice."""
    utterance = np.array([patterns[i].utterance for i, _ in candidates])
    first = np.array([patterns[i].start + o for i, o in candidates])
    out = np.zeros(len(candidates), bool)
    for u, b, n in held:
        out |= (utterance == u) & (first < b + n) & (b < first + frames)
    return out


def _shown_again(path: Sequence[int], layers: Sequence[list[tuple[int, int]]]) -> list[tuple[int, int]]:
    """``(layer, candidate)`` of the windows on ``path`` shown already by an earlier window than the one
    just before (which a window of its pattern can only continue)."""
    seen: dict[tuple[int, int], int] = {}
    out = []
    for k, j in enumerate(path):
        key = layers[k][j]
        if key in seen and seen[key] < k - 1:
            out.append((k, j))
        seen.setdefault(key, k)
    return out


def _viterbi(
    pieces: Sequence[tuple[tuple[str, ...], int, int]],
    layers: Sequence[list[tuple[int, int]]],
    entry: np.ndarray,
    first: Sequence[np.ndarray],
    last: Sequence[np.ndarray],
    jolts: Callable[[int], Callable[[np.ndarray, np.ndarray], np.ndarray]],
    exit_cost: np.ndarray,
    penalty: Sequence[np.ndarray],
) -> tuple[list[int], bool]:
    """The cheapest path of candidate indices through ``layers``: ``entry`` the cost of each first
    candidate, Eq. 4.14 between the states of each window's ``last`` frame and the next one's
    ``first``, and ``jolts(k)`` of the joins into layer ``k`` (:func:`_with_jolts`), ``exit_cost`` of
    each last candidate, each candidate's ``penalty`` added (inf: not while any other path is finite);
    and whether it is finite: no replay and no penalised candidate on it."""
    total = entry
    clean = bool(np.isfinite(total + penalty[0]).any())
    total = _penalised(total, penalty[0])
    back = []
    for k in range(1, len(layers)):
        cost = _cost(last[k - 1], first[k])
        join = total[:, None] + cost + penalty[k][None, :]
        step = join + _replay(layers[k - 1], pieces[k - 1][1], layers[k])
        if not np.isfinite(step).any():  # one pattern of the kind only: it must play again
            step, clean = join, False
        if not np.isfinite(step).any():  # every candidate penalised: the cost alone decides
            step, clean = total[:, None] + cost, False
        step = _with_jolts(step, jolts(k))
        back.append(np.argmin(step, axis=0))
        total = step[back[-1], np.arange(step.shape[1])]
    total = total + exit_cost
    j = int(np.argmin(total))
    clean = clean and bool(np.isfinite(total[j]))
    path = [j]
    for b in reversed(back):
        j = int(b[j])
        path.append(j)
    path.reverse()
    return path, clean


def _penalised(total: np.ndarray, penalty: np.ndarray) -> np.ndarray:
    """``total + penalty``, or ``total`` where that leaves nothing finite."""
    out = total + penalty
    return out if np.isfinite(out).any() else total
