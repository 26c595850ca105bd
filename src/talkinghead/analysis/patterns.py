"""Head-motion patterns cut from the recorded head poses (thesis sec. 4.1).

A person's head moves away from looking straight ahead and comes back. A *pattern* is such an excursion
of one recording: it starts at a frame near the speaker's straight-ahead pose and ends where the head
first comes back near that frame's pose (Eq. 4.1; :func:`cut`), so that patterns can follow each other,
each beginning and ending about where the last one ended. Every frame carries
its pose, speed and acceleration (Eq. 4.2–4.13, :func:`motion`); every pattern a tag (Table 4.1):

* ``speaking`` where the speaker talks through at least half of it (voice activity: frames whose phone
  is not silence), ``listening`` where not but the head moves (mean rotation speed of at least
  :data:`IDLE_SPEED`), ``idle`` where it hardly moves;
* ``nod`` or ``shake`` where one rotation dominates and swings back and forth (``rx``: a nod, ``ry``: a
  shake; :func:`semantic_tag`), whatever else the speaker does; the nods and shakes inside longer
  movements are patterns of their own as well (:func:`gestures`);
* ``start`` and ``end``: the first and the last still stretch of a recording that looks straight ahead
  (:data:`STILL_SECONDS`), with which a synthesized background sequence begins and ends.

A recording with a sidecar ``NAME.motion.tsv`` (:data:`MOTION_SUFFIX`) has the patterns it lists instead.

Units: rotations in degrees, translations in hundredths of the speaker's median distance to the camera
(``tz``, :mod:`talkinghead.vision.motion`), so that one degree and one hundredth (5 mm at half a metre) weigh alike (``w_rt = 1`` in
Eq. 4.1) whatever the camera's scale. The poses are those of ``backgrounds/poses.parquet``; the patterns
are ``patterns.parquet`` (:data:`~talkinghead.database.layout.PATTERN_SCHEMA`), speeds in those units
per second.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from talkinghead.errors import InputError
from talkinghead.series import true_runs
from talkinghead.vision.motion import motion, pose_distance, pose_units

NEAR = 4.0
"""Pose distance (Eq. 4.1, in the units above) within which a frame counts as the pattern's start pose or
the straight-ahead pose."""
LEAVE = 5.0
"""Pose distance from its first frame beyond which the head has left a pattern's start pose."""
NEAR_SHARE = 10.0
"""Percent: in a recording that moves all the time the nearest tenth of its frames are near its
straight-ahead pose, however far that is (the head passes through it quickly)."""
MIN_SECONDS = 1.0
"""The shortest pattern: a shorter excursion is a twitch, not a movement to select."""
MAX_SECONDS = 20.0
"""The longest pattern (the thesis' patterns last 14 s on average)."""
IDLE_SPEED = 6.0
"""Degrees per second: a pattern not spoken in whose mean rotation speed is below this is ``idle``."""
STILL_SPEED = 8.0
"""Degrees per second: frames slower than this, near the straight-ahead pose, are still."""
STILL_SECONDS = 0.4
"""The shortest still stretch that serves as a ``start`` or ``end`` pattern."""
SWING_DEGREES = 4.0
"""A nod or a shake swings its rotation through at least this range, back and forth at least twice."""
DOMINANCE = 2.0
"""A nod's ``rx`` (a shake's ``ry``) varies this many times more than the other rotation."""
GESTURE_SECONDS = (0.8, 1.2, 1.6)
"""Lengths of the windows in which a nod or a shake is looked for inside a recording (:func:`gestures`)."""
GESTURE_STEP = 0.2
"""Seconds between the starts of those windows."""
SPEAKING_SHARE = 0.5
"""Share of a pattern's frames with voice above which it is ``speaking``."""
TAGS = ("speaking", "listening", "idle", "nod", "shake", "start", "end")
"""Every tag a pattern may carry (Table 4.1 and the start and end patterns)."""


@dataclass(frozen=True)
class Recording:
    """One recording's frames as the patterns need them: ``poses`` ``(F, 6)`` ``rx ry rz`` (rad) ``tx ty
    tz``, ``valid`` ``(F,)`` where a face was found, ``voiced`` ``(F,)`` where the speaker talks."""

    utterance: str
    poses: np.ndarray
    valid: np.ndarray
    voiced: np.ndarray


@dataclass(frozen=True)
class Tagged:
    """A pattern a person tagged: seconds ``start`` to ``end`` of an utterance, and its ``tag``."""

    start: float
    end: float
    tag: str


MOTION_SUFFIX = ".motion.tsv"
"""The sidecar of a video with its head-motion patterns tagged by hand: ``start end tag`` per line
(seconds on the video's clock, a tag of :data:`TAGS`; ``#`` starts a comment)."""


def parse_motion_tags(text: str, where: str, start: float = 0.0, end: float | None = None) -> list[Tagged]:
    """The tagged patterns of a sidecar's ``text`` (named ``where`` in errors) that fall in the span
    ``start`` … ``end`` (s) of its video, on the span's clock and clipped to it."""
    out = []
    for n, line in enumerate(text.splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        try:
            a, b, tag = float(fields[0]), float(fields[1]), fields[2]
            if len(fields) != 3 or not (np.isfinite(a) and np.isfinite(b)) or b <= a or a < 0:
                raise ValueError
        except (ValueError, IndexError):
            raise InputError(f"{where}:{n}: expected 'start end tag' (seconds, start < end), got {line.strip()!r}") from None
        if tag not in TAGS:
            raise InputError(f"{where}:{n}: unknown tag {tag!r}; give one of {', '.join(TAGS)}")
        a, b = max(a, start) - start, (b if end is None else min(b, end)) - start
        if b > a:
            out.append(Tagged(a, b, tag))
    return out


def read_motion_tags(video: Path, start: float = 0.0, end: float | None = None) -> list[Tagged] | None:
    """The tagged patterns of ``video``'s sidecar (:data:`MOTION_SUFFIX`) in its span, None without one."""
    side = video.with_name(video.stem + MOTION_SUFFIX)
    if not side.is_file():
        return None
    try:
        text = side.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{side}: cannot read it ({e}); give a UTF-8 text file") from None
    return parse_motion_tags(text, str(side), start, end)


def semantic_tag(poses: np.ndarray) -> str | None:
    """``nod`` when ``rx`` dominates the rotation (:data:`DOMINANCE`) and swings back and forth
    through :data:`SWING_DEGREES` at least twice, ``shake`` likewise for ``ry``, else None
    (``poses`` in :func:`pose_units`)."""
    for axis, other, tag in ((0, 1, "nod"), (1, 0, "shake")):
        x = poses[:, axis]
        if np.std(x) < DOMINANCE * np.std(poses[:, other]):
            continue
        # turning points of the swing: extremes that differ from the last kept one by the swing's size
        turns, last, direction = 0, x[0], 0
        for value in x[1:]:
            step = value - last
            if (direction >= 0 and step <= -SWING_DEGREES) or (direction <= 0 and step >= SWING_DEGREES):
                turns += 1
                direction = -1 if step < 0 else 1
                last = value
            elif (direction > 0 and value > last) or (direction < 0 and value < last):
                last = value
        if turns >= 3:  # there and back, and there again
            return tag
    return None


def gestures(poses: np.ndarray, fps: float) -> list[tuple[int, int, str]]:
    """``[start, stop)`` frames and tag of every nod and shake inside one run of valid ``poses``
    (:func:`pose_units`): windows of :data:`GESTURE_SECONDS` moved by :data:`GESTURE_STEP` that
    :func:`semantic_tag` calls a nod or a shake, overlapping ones of one tag merged. A person nods
    in the middle of a longer movement, so the cut patterns seldom are nods themselves; these are
    extra patterns on the same frames."""
    step = max(1, round(GESTURE_STEP * fps))
    hits = sorted((a, a + n, tag) for n in {max(2, round(s * fps)) for s in GESTURE_SECONDS}
                  for a in range(0, len(poses) - n + 1, step)
                  if (tag := semantic_tag(poses[a : a + n])) is not None)  # fmt: skip
    out: list[tuple[int, int, str]] = []
    for tag in ("nod", "shake"):
        for a, b, _ in (h for h in hits if h[2] == tag):
            if out and out[-1][2] == tag and a < out[-1][1]:
                out[-1] = (out[-1][0], max(out[-1][1], b), tag)
            else:
                out.append((a, b, tag))
    return out


def cut(poses: np.ndarray, neutral: np.ndarray, fps: float) -> list[tuple[int, int]]:
    """``[start, stop)`` frames of the patterns of one run of valid ``poses`` (:func:`pose_units`).

    A pattern starts at a frame near ``neutral`` (:data:`NEAR`, or the recording's nearest
    :data:`NEAR_SHARE` percent), the head leaves that pose (farther than :data:`LEAVE`) and the pattern
    ends where it first comes back near it, at least :data:`MIN_SECONDS` on; when it does not come back
    within :data:`MAX_SECONDS`, at the frame of those nearest to it (Eq. 4.1). A head that never
    leaves gives still patterns of :data:`MAX_SECONDS`. The next pattern starts where one ended."""
    n = len(poses)
    lo, hi = round(MIN_SECONDS * fps), round(MAX_SECONDS * fps)
    to_neutral = pose_distance(poses, neutral)
    near = to_neutral <= max(NEAR, float(np.percentile(to_neutral, NEAR_SHARE)))
    out: list[tuple[int, int]] = []
    i = int(np.argmax(near)) if near.any() else n
    while i + lo < n:
        last = min(i + hi, n - 1)
        d = pose_distance(poses[i : last + 1], poses[i])
        away = np.flatnonzero(d > LEAVE)
        if away.size == 0:
            j = last
        else:
            back = np.flatnonzero(d[max(int(away[0]), lo) :] <= NEAR)
            j = i + (max(int(away[0]), lo) + int(back[0]) if back.size else lo + int(np.argmin(d[lo:])))
        out.append((i, j + 1))
        later = np.flatnonzero(near[j:])
        i = j + int(later[0]) if later.size else n
    return out


def _pattern_row(rec: Recording, units: np.ndarray, fps: float, start: int, stop: int, tag: str) -> dict:
    v, a = motion(units[start:stop], fps)
    return {
        "tag": tag,
        "utterance": rec.utterance,
        "start": start,
        "end": stop,
        "start_time": start / fps,
        "end_time": stop / fps,
        "mean_speed_r": float(np.linalg.norm(v[:, :3], axis=1).mean()),
        "mean_speed_t": float(np.linalg.norm(v[:, 3:], axis=1).mean()),
        "mean_accel_r": float(np.linalg.norm(a[:, :3], axis=1).mean()),
        "mean_accel_t": float(np.linalg.norm(a[:, 3:], axis=1).mean()),
    }


def _tag(rec: Recording, units: np.ndarray, start: int, stop: int, speed_r: float) -> str:
    """The tag of the cut pattern ``start`` … ``stop`` of mean rotation speed ``speed_r``."""
    semantic = semantic_tag(units[start:stop])
    if semantic is not None:
        return semantic
    if np.mean(rec.voiced[start:stop]) >= SPEAKING_SHARE:
        return "speaking"
    return "listening" if speed_r >= IDLE_SPEED else "idle"


def _still_ends(units: np.ndarray, neutral: np.ndarray, fps: float, first: int) -> list[tuple[int, int, str]]:
    """The ``start`` and ``end`` patterns of one valid run beginning at frame ``first``."""
    v, _ = motion(units, fps)
    still = (pose_distance(units, neutral) <= NEAR) & (np.linalg.norm(v[:, :3], axis=1) <= STILL_SPEED)
    runs = [(a, b) for a, b in true_runs(still) if b - a >= STILL_SECONDS * fps]
    if not runs:
        return []
    out = [(first + runs[0][0], first + runs[0][1], "start")]
    if len(runs) > 1:
        out.append((first + runs[-1][0], first + runs[-1][1], "end"))
    return out


def extract_patterns(
    recordings: Sequence[Recording], fps: float, given: Mapping[str, Sequence[Tagged]] | None = None
) -> dict[str, list]:
    """The patterns of every recording, as the columns of ``patterns.parquet``. A recording's
    straight-ahead pose is its median pose (the speaker looks ahead most of the time; the camera and
    where the speaker sits differ between recordings, so one pose for all would not do). ``given``:
    per utterance, the patterns a person tagged (:func:`read_motion_tags`), used instead of the cut."""
    given = given or {}
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"head-motion patterns: the frame rate must be positive, got {fps}")
    valid_poses = [r.poses[r.valid] for r in recordings if np.any(r.valid)]
    rows: list[dict] = []
    if not valid_poses:
        return _columns(rows)
    distance = float(np.median(np.vstack(valid_poses)[:, 5]))
    for rec in recordings:
        units = pose_units(rec.poses, distance)
        ok = np.asarray(rec.valid, bool) & np.isfinite(units).all(axis=1)
        if not ok.any():
            continue
        if rec.utterance in given:
            for t in given[rec.utterance]:
                a, b = round(t.start * fps), min(round(t.end * fps), len(units))
                if b - a >= 2:
                    rows.append(_pattern_row(rec, units, fps, a, b, t.tag))
            continue
        neutral = np.median(units[ok], axis=0)
        for first, stop in true_runs(ok):
            run = units[first:stop]
            for a, b in cut(run, neutral, fps):
                row = _pattern_row(rec, units, fps, first + a, first + b, "")
                row["tag"] = _tag(rec, units, first + a, first + b, row["mean_speed_r"])
                rows.append(row)
            for a, b, tag in _still_ends(run, neutral, fps, first):
                rows.append(_pattern_row(rec, units, fps, a, b, tag))
            for a, b, tag in gestures(run, fps):
                rows.append(_pattern_row(rec, units, fps, first + a, first + b, tag))
    return _columns(rows)


def _columns(rows: list[dict]) -> dict[str, list]:
    names = ("tag", "utterance", "start", "end", "start_time", "end_time", "mean_speed_r", "mean_speed_t",
             "mean_accel_r", "mean_accel_t")  # fmt: skip
    return {k: [r[k] for r in rows] for k in names}
