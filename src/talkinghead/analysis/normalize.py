"""Stage 3 of the build, per recording: the head pose of every frame against the speaker's 3D mask,
the normalized mouth image with its alpha (its own frame's skin, :mod:`talkinghead.vision.region`)
and MediaPipe's lips mapped into the view (thesis sec. 2.2.1)."""

from __future__ import annotations

import cv2
import numpy as np

from talkinghead.analysis.cache import UtteranceResult
from talkinghead.analysis.recordings import Recording
from talkinghead.analysis.settings import BuildSettings
from talkinghead.analysis.track import Track
from talkinghead.speech.timing import Timing
from talkinghead.vision.aam.scheme import lips_from_mediapipe
from talkinghead.vision.landmarks import FACE_OVAL, LIPS_INNER, LIPS_OUTER, FaceTrack, eye_openness
from talkinghead.vision.mask import FaceMask
from talkinghead.vision.normalize import Normalizer, ViewSpec
from talkinghead.vision.pose import estimate_poses
from talkinghead.vision.region import polygon_mask, skin_region
from talkinghead.vision.video import read_frames_at


def normalize_recording(rec: Recording, t: Track, mask: FaceMask, settings: BuildSettings) -> UtteranceResult:
    """Pose per frame, normalized mouth images and MediaPipe's lips in the view (runs in a worker).

    The frames are read again as the track stage read them (the recording's span on the database's
    clock ``t.fps``), so frame ``i`` here is the track's frame ``i``; ``frame`` numbers them on that
    clock from the file's start (a part of a long recording starts at its span's first frame)."""
    w, h = settings.mouth_size
    normalizer = Normalizer(mask, ViewSpec(width=w, height=h, mouth_width=settings.mouth_width))
    track = FaceTrack(points=t.points, valid=t.valid, faces=t.faces)
    poses = estimate_poses(track, mask, t.size)
    n = len(track)
    mouths = np.zeros((n, h, w, 3), np.uint8)
    alpha = np.zeros((n, h, w), np.uint8)
    lips = np.full((n, 20, 2), np.nan, np.float32)
    valid = poses.valid & t.valid
    for i, frame in enumerate(read_frames_at(rec.video, t.fps, rec.start, rec.end)):
        if i >= n:
            break
        if not valid[i]:
            continue
        pose = poses[i]
        rgb, visible = normalizer.view(frame, pose, cv2.INTER_CUBIC)
        mouths[i] = rgb
        outer = normalizer.to_view(t.points[i, LIPS_OUTER], pose)
        inner = normalizer.to_view(t.points[i, LIPS_INNER], pose)
        lips[i] = lips_from_mediapipe(outer, inner)
        # this frame's own skin: inside its own face outline, whatever the jaw does
        skin = skin_region((h, w), normalizer.to_view(t.points[i, FACE_OVAL], pose), normalizer.nose_y,
                           polygon_mask(outer, (h, w)) > 0, settings.mouth_width, margin=settings.outline_margin)  # fmt: skip
        alpha[i] = np.clip(skin * visible * 255.0 + 0.5, 0, 255).astype(np.uint8)
    timing = Timing.from_dict(t.timing)
    phones, words = timing.phones_at_frames(t.fps, n), timing.words_at_frames(t.fps, n)
    return UtteranceResult(
        utterance=rec.id,
        source=str(rec.video),
        expression=rec.expression,
        changes=rec.changes,
        kind=rec.kind if t.has_speech else "conversation",
        fps=t.fps,
        time=np.arange(n) / t.fps,
        frame=round(rec.start * t.fps) + np.arange(n),
        phone=phones,
        word=words,
        valid=valid,
        pose=poses.vector,
        landmarks=lips,
        mouths=mouths,
        alpha=alpha,
        timing=t.timing,
        av_offset=t.av_offset,
        eyes=np.where(valid, eye_openness(t.points), np.nan),
    )
