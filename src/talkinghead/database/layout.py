"""The speaker database's directory layout (format version :data:`FORMAT_VERSION`; DESIGN.md, "Speaker database").

One speaker is one directory::

    speakers/anna/
      speaker.json            format_version, fps, mouth_size [w, h], phone set, sources, backgrounds,
                              analysis settings, weights, models, mouths (image store description)
      frames.parquet          one row per recorded frame (columns: FRAME_SCHEMA, and in newer
                              builds SMILE_INTENSITY)
      timings.parquet         every utterance's timed words and phones (TIMING_SCHEMA); frames refer
                              to their phone by ``phone_seg``
      mouths.zarr/            zarr v3 group: ``images`` N×H×W×3 uint8, chunks of one image, zstd;
                              ``alpha`` N×H×W uint8 (one chunk per image) or, when every frame has
                              the same mask, one shared H×W array (``speaker.json``
                              ``mouths.alpha`` says which: ``"per_image"`` or ``"shared"``)
      models/                 pca.npz (MouthPCA), phone_distance.npz (M, Eq. 2.2),
                              switching.npz (Eq. 3.1–3.2, only when both expressions were recorded),
                              aam.npz, mask3d.npz, lips_audio.npz and lips_sound.npz (the audio lip
                              models), shading.npz (each utterance's lighting), … (arrays handed over
                              by their builders)
      backgrounds/poses.parquet   per-frame head pose of every recorded utterance (BACKGROUND_SCHEMA,
                              and in newer builds BACKGROUND_EYES);
                              the videos themselves stay where they are: ``speaker.json``
                              ``backgrounds[].video`` is their path
      patterns.parquet        head-motion patterns (PATTERN_SCHEMA; may be empty)
"""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow as pa

from talkinghead.errors import InputError

FORMAT_VERSION = 1
"""Version of the directory format; readers refuse any other."""
SPEAKER_JSON = "speaker.json"
FRAMES = "frames.parquet"
TIMINGS = "timings.parquet"
MOUTHS = "mouths.zarr"
MODELS = "models"
LIP_MODEL = "lips_audio"
"""``models/lips_audio.npz``: the audio lip model's arrays and its held-out predictions of every row."""
LIP_SOUND_MODEL = "lips_sound"
"""``models/lips_sound.npz``: the same from the sound alone, for speech whose phones were recognised."""
BACKGROUND_POSES = "backgrounds/poses.parquet"
PATTERNS = "patterns.parquet"
REPORT = "report.json"
"""What the database can do (``app.capability``), kept beside it after the build; not part of the
database itself (it is complete without it)."""
POSE_COLUMNS = ("rx", "ry", "rz", "tx", "ty", "tz")
"""Head pose per frame: Euler angles rx, ry, rz (rad; rx > 0 bows, ry > 0 turns the nose to the image's left, rz > 0 tilts clockwise) and translation, as ``vision.pose`` estimates them."""
PHONE_SET = "SAPI 5.1 American English (43 phones, 22 visemes, Table 2.1)"

_F32 = pa.float32()
_F64 = pa.float64()
FRAME_SCHEMA = pa.schema(
    [
        ("utterance", pa.string()),  # utterance id (speaker.json sources[].utterance)
        ("frame", pa.int32()),  # frame index in its recording
        ("time", _F64),  # s, timestamp of the frame in its recording
        ("phone", pa.string()),  # SAPI phone at the frame, "sil" for silence
        ("phone_seg", pa.int32()),  # index of that phone in the utterance's phones (timings), -1: none
        ("phone_prev", pa.string()),  # phone context: the previous and next phone segments' labels
        ("phone_next", pa.string()),  # ("sil" beyond the ends of the utterance)
        ("viseme", pa.int8()),  # 1–22 (Table 2.1)
        ("word", pa.string()),  # word spoken at the frame, "" in pauses
        ("expression", pa.string()),  # "neutral", "smile", …
        ("kind", pa.string()),  # "speech" or "conversation"
        ("valid", pa.bool_()),  # the face was found
        *((c, _F64) for c in POSE_COLUMNS),
        ("mouth_width", _F32),  # pixels of the normalized mouth image
        ("outer_height", _F32),
        ("inner_height", _F32),  # 0 at a closure
        ("teeth", _F32),  # 0–1
        ("tongue", _F32),  # 0–1
        ("pca", pa.list_(_F32)),  # PCA coefficients (models/pca.npz), same length in every row
        ("landmarks", pa.list_(_F32)),  # lip landmarks x0, y0, x1, y1, … in mouth-image pixels
        ("image", pa.int32()),  # index into mouths.zarr
    ]
)
TIMING_SCHEMA = pa.schema(
    [
        ("utterance", pa.string()),
        ("tier", pa.string()),  # "phones" or "words"
        ("index", pa.int32()),  # position in its tier (phone_seg refers to it)
        ("label", pa.string()),
        ("start", _F64),
        ("end", _F64),
    ]
)
BACKGROUND_SCHEMA = pa.schema(
    [
        ("utterance", pa.string()),
        ("frame", pa.int32()),
        ("time", _F64),
        ("valid", pa.bool_()),
        *((c, _F64) for c in POSE_COLUMNS),
    ]
)
PATTERN_SCHEMA = pa.schema(
    [
        ("tag", pa.string()),  # speaking, listening, idle, nod, shake, start, end (sec. 4.1)
        ("utterance", pa.string()),  # the background sequence it comes from
        ("start", pa.int32()),  # first frame
        ("end", pa.int32()),  # last frame + 1
        ("start_time", _F64),
        ("end_time", _F64),
        ("mean_speed_r", _F64),  # mean |v_R| (Eq. 4.2–4.4), rad/s
        ("mean_speed_t", _F64),  # mean |v_T|
        ("mean_accel_r", _F64),  # mean |a_R| (Eq. 4.5–4.7)
        ("mean_accel_t", _F64),
    ]
)
PATTERN_SCENE = "scene"
"""An int32 column of ``patterns.parquet`` beside :data:`PATTERN_SCHEMA`: the scene of the pattern's
recording (:mod:`talkinghead.vision.scenes`); databases built before it lack it."""
BACKGROUND_EYES = "eyes"
"""A float32 column of ``backgrounds/poses.parquet`` beside :data:`BACKGROUND_SCHEMA`: how far the eyes are
open in the frame (:func:`~talkinghead.vision.landmarks.eye_openness`, NaN without a face); databases
built before it lack it."""
SMILE_INTENSITY = "smile_intensity"
"""A float32 column of ``frames.parquet`` beside :data:`FRAME_SCHEMA`: how much the frame's lips smile,
0–1 (:mod:`talkinghead.models.smiles`), whatever its ``expression`` label; databases built before it
lack it."""
MODEL_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def rebuild_hint(path: Path | str) -> str:
    """What to tell a user whose database at ``path`` cannot be read."""
    return f"restore it from a copy, or rebuild it with `talkinghead build RECORDINGS -o {path}`"


class DamagedDatabase(InputError):
    """A speaker database at ``path`` whose part ``what`` is missing or damaged."""

    def __init__(self, path: Path, what: str) -> None:
        self.path = Path(path)
        self.what = what
        super().__init__(f"{path}: the speaker database is damaged: {what}; {rebuild_hint(path)}")


def damaged(path: Path, what: str) -> DamagedDatabase:
    """The error of a database at ``path`` whose ``what`` is wrong (every reader raises this one)."""
    return DamagedDatabase(path, what)
