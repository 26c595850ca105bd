"""The synthetic actor: renders a whole recording session of the rigged photo, exactly as a real one.

A session is a folder of takes, each ``NAME.mp4`` (H.264 video + AAC audio from the TTS, the piper
"joe" voice whose phone durations are exact), ``NAME.txt`` (the transcript), ``NAME.timing.json``
(the exact word and phone timing) and ``NAME.truth.npz`` (the ground truth: phones, pose,
landmarks, controls and expression per frame), plus ``session.jsonl``, the manifest
``talkinghead build`` reads (DESIGN.md "Recordings": ``video``, ``text``, ``expression``
neutral|smile|smile_after, ``kind`` speech|conversation; the build aligns the audio as for real
recordings), and ``session.timed.jsonl``, the same with each take's exact timing. It follows the
thesis' recording protocol: sentences read neutral, smiling while speaking, smiling after speaking,
and conversation with nods, shakes and turns.

Per take: TTS → exact phone timing → per-frame controls (:mod:`talkinghead.studio.trajectories`)
→ deformed, posed mesh (:mod:`talkinghead.studio.rig`) → piecewise-affine warp of the photo
(:mod:`talkinghead.studio.warp`) → inner mouth (:mod:`talkinghead.studio.inner_mouth`) → frames
streamed into the video writer. Every file is written atomically; the manifest comes last, so a
session folder with a manifest is complete.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from talkinghead.analysis.recordings import TIMING_SUFFIX
from talkinghead.errors import InputError
from talkinghead.export.video import write_video
from talkinghead.files import atomic_path, write_text_atomic
from talkinghead.markup import strip_tags
from talkinghead.npz import DamagedFile, read_npz, write_npz
from talkinghead.speech.audio import Audio
from talkinghead.speech.engines import PiperEngine
from talkinghead.speech.timing import Timing
from talkinghead.speech.tts import Speech, TTSEngine, speak
from talkinghead.speech.utterance import concatenate, silence
from talkinghead.studio import rig
from talkinghead.studio.inner_mouth import MouthPoints, draw_inner_mouth
from talkinghead.studio.trajectories import (
    SMILE_SIZES,
    Gesture,
    articulation,
    blink_track,
    head_motion,
    smile_track,
)
from talkinghead.studio.warp import Warper
from talkinghead.vision.landmarks import CHIN, LIPS_INNER, LOWER_LIP_INNER, N_MESH, UPPER_LIP_INNER

FPS = 25.0
MANIFEST = "session.jsonl"
"""The session's manifest: ``build`` aligns every take's audio, as for real recordings."""
TIMED_MANIFEST = "session.timed.jsonl"
"""The same takes with their exact TTS timing (``NAME.timing.json``): ``build`` uses it instead of
aligning, so every database frame has the phone the actor articulated (the default speaker)."""
TRUTH_SUFFIX = ".truth.npz"
EXPRESSIONS = ("neutral", "smile", "smile_after")
KINDS = ("speech", "conversation")
SWITCH_EVERY = 3
"""Words between the changes of expression of a switch take: a change every 0.6–1 s, so a take of ten
words holds three, each in a word of its own."""
ROOM_TONE = 3e-4
"""RMS of the faint noise under the pauses (digital silence sounds, and aligns, unnaturally)."""


@dataclass(frozen=True)
class Take:
    """One take of the session: what is said (text, may hold ``<break>`` tags), how, and for how long
    around it (``lead``/``tail`` seconds of silence). ``smile_size`` is a key of
    :data:`~talkinghead.studio.trajectories.SMILE_SIZES`; ``gestures`` are the conversation's head
    movements. ``smile_words`` ``((first, stop), …)`` (a ``smile`` take only): the smile covers the
    spoken words ``first … stop − 1`` of each span (stop None: to the end), so the expression changes
    while the take is spoken (its manifest row gives the ``changes``). Each change is centred in the
    longest phone of the word it happens at (``first``; ``stop`` for a fall): the frames either side
    of it show one phone, so a selection can use the recorded change wherever that viseme lasts."""

    name: str
    text: str
    expression: str = "neutral"
    kind: str = "speech"
    smile_size: str = "medium"
    gestures: tuple[Gesture, ...] = ()
    lead: float = 0.3
    tail: float = 0.4
    smile_words: tuple[tuple[int, int | None], ...] = ()

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "/\\") or self.name.startswith("."):
            raise InputError(f"take name {self.name!r}: give a plain file name")
        if self.expression not in EXPRESSIONS:
            raise InputError(f"take {self.name}: expression {self.expression!r} is not one of {EXPRESSIONS}")
        if self.kind not in KINDS:
            raise InputError(f"take {self.name}: kind {self.kind!r} is not one of {KINDS}")
        if self.smile_size not in SMILE_SIZES:
            raise InputError(
                f"take {self.name}: smile size {self.smile_size!r} is not one of {tuple(SMILE_SIZES)}"
            )
        if self.lead < 0 or self.tail < 0:
            raise InputError(f"take {self.name}: lead and tail must be >= 0 s")
        if self.smile_words:
            edges = [x for a, b in self.smile_words for x in (a, b) if x is not None]
            ok = self.expression == "smile" and edges[0] >= 0 and all(np.diff(edges) > 0)
            ok = ok and all(b is not None for _, b in self.smile_words[:-1])
            if not ok:
                raise InputError(f"take {self.name}: smile_words {self.smile_words} needs a smile take and rising "
                                 "spans (first, stop) of words, 0 <= first < stop (the last stop None: to the end)")  # fmt: skip


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of a rendered take, one row per video frame.

    ``phones`` (N,) SAPI phone at each frame centre (exact TTS timing); ``angles`` (N, 3) head
    rotation rx, ry, rz in degrees (``R = Rz·Ry·Rx`` applied to the photo's face, the convention of
    :mod:`talkinghead.vision.pose`); ``translation`` (N, 3) pixels; ``landmarks`` (N, 478, 3) the
    rig's mesh in frame pixels (MediaPipe topology); ``controls`` (N, C) the rig controls;
    ``smile`` and ``blink`` (N,) 0–1; ``expression`` (N,) ``neutral``/``smile`` per frame;
    ``inner_gap`` (N,) the inner-lip gap at the centre (px); ``timing`` the exact word/phone timing."""

    fps: float
    phones: np.ndarray
    angles: np.ndarray
    translation: np.ndarray
    landmarks: np.ndarray
    controls: np.ndarray
    smile: np.ndarray
    blink: np.ndarray
    expression: np.ndarray
    inner_gap: np.ndarray
    timing: Timing
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.phones)

    def save(self, path: str | os.PathLike) -> None:
        """Write as a compressed ``.npz`` (atomically)."""

        meta = {"fps": self.fps, "timing": self.timing.to_dict(), "controls": list(rig.CONTROLS), **self.meta}
        arrays = {
            "meta": np.array(json.dumps(meta)),
            "phones": self.phones.astype(str),
            "angles": self.angles.astype(np.float32),
            "translation": self.translation.astype(np.float32),
            "landmarks": self.landmarks.astype(np.float32),
            "controls": self.controls.astype(np.float32),
            "smile": self.smile.astype(np.float32),
            "blink": self.blink.astype(np.float32),
            "expression": self.expression.astype(str),
            "inner_gap": self.inner_gap.astype(np.float32),
        }
        with atomic_path(path) as tmp:
            write_npz(tmp, arrays, compressed=True)

    @staticmethod
    def load(path: str | os.PathLike) -> Truth:
        """Read a ``.truth.npz`` (InputError if it is missing or damaged)."""
        try:
            arrays = read_npz(path, required=("meta",))
            meta = json.loads(str(arrays.pop("meta")))
        except (DamagedFile, ValueError) as exc:
            raise InputError(
                f"{path}: not a readable ground-truth file ({exc}); render the session again"
            ) from None
        fps = float(meta.pop("fps"))
        timing = Timing.from_dict(meta.pop("timing"))
        return Truth(fps=fps, timing=timing, meta=meta, **arrays)


# --- one take -------------------------------------------------------------------------------------


def _speech(take: Take, rng: np.random.Generator, engine: TTSEngine):
    """The take's audio and exact timing: TTS speech with ``lead``/``tail`` pauses and room tone."""

    spoken = speak(take.text, engine=engine)
    rate = spoken.audio.rate
    parts = [silence(take.lead, rate, spoken.engine), spoken, silence(take.tail, rate, spoken.engine)]
    whole = concatenate(parts, rate, spoken.engine)
    noise = rng.normal(0.0, ROOM_TONE, len(whole.audio.samples)).astype(np.float32)
    audio = Audio(np.clip(whole.audio.samples + noise, -1.0, 1.0), rate)
    return Speech(audio, whole.timing, whole.engine)


def take_tracks(take: Take, timing: Timing, fps: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Per-frame controls, pose and labels of a take with speech ``timing`` (pure, seeded)."""
    n = timing.frame_count(fps)
    times = (np.arange(n) + 0.5) / fps
    speech_end = timing.words[-1].end if timing.words else 0.0
    size = SMILE_SIZES[take.smile_size]
    spans = [(_change_time(take, timing, a), _change_time(take, timing, b)) for a, b in take.smile_words]
    smile = smile_track(times, take.expression, size, speech_end, spans=spans)
    controls = articulation(timing, times, smile)
    controls[:, rig.C["smile"]] = smile
    controls[:, rig.C["blink"]] = blink_track(times, rng)
    sway = 1.5 if take.kind == "conversation" else 1.0
    angles, shift = head_motion(times, rng, timing, take.gestures, sway=sway)
    expression = (
        np.where(smile >= 0.5 * size, "smile", "neutral")
        if take.expression != "neutral"
        else np.full(n, "neutral")
    )
    return {
        "times": times,
        "controls": controls,
        "angles": angles,
        "translation": shift,
        "smile": smile,
        "expression": expression,
        "phones": np.array(timing.phones_at_frames(fps, n)),
    }


def _change_time(take: Take, timing: Timing, word: int | None) -> float | None:
    """When a take's smile changes at spoken ``word`` (None, or the first word: not at all): the
    middle of the word's longest phone."""
    words = timing.words
    if word is None or word == 0:
        return None
    if word >= len(words):
        raise InputError(f"take {take.name}: smile_words {take.smile_words} for {len(words)} spoken words")
    w = words[word]
    inside = [p for p in timing.phones if p.start >= w.start - 1e-6 and p.end <= w.end + 1e-6] or [w]
    longest = max(inside, key=lambda p: p.end - p.start)
    return (longest.start + longest.end) / 2


def label_changes(expression: np.ndarray, fps: float) -> list[list]:
    """A take's changes of expression for its manifest row (``[[seconds, expression], …]``): each
    frame whose label differs from the one before, at the time its frame begins."""
    e = np.asarray(expression).astype(str)
    at = np.flatnonzero(e[1:] != e[:-1]) + 1
    return [[round(float(i) / fps, 4), str(e[i])] for i in at.tolist()]


def posed_shapes(
    face: rig.Face, controls: np.ndarray, angles_deg: np.ndarray, translation: np.ndarray
) -> np.ndarray:
    """(N, 478 + VIRTUAL, 3) the rig's points per frame, deformed and posed, in frame pixels."""
    return rig.pose_points(rig.shapes(face, controls), np.radians(angles_deg), translation, face.pivot)


def render_frames(
    face: rig.Face, points: np.ndarray, angles_deg: np.ndarray, translation: np.ndarray
) -> Iterator[np.ndarray]:
    """The frames (H, W, 3) uint8 of posed rig points (N, P, 3), one at a time."""

    warper = Warper(face.image, face.source_vertices, face.triangles)
    anchors = rig.posed_anchors(face, np.radians(angles_deg), translation)
    scale = face.mouth_width
    for i in range(len(points)):
        p = points[i]
        verts = np.concatenate([p[:N_MESH], anchors[i]])
        img, covered = warper.warp(verts[:, :2], verts[:, 2])
        mouth = MouthPoints(
            lips=p[LIPS_INNER, :2],
            upper_teeth=p[rig.UPPER_TEETH, :2],
            lower_teeth=p[rig.LOWER_TEETH, :2],
            tongue=p[rig.TONGUE, :2],
            tip=p[rig.TONGUE_TIP, :2],
            width=scale,
        )
        yield draw_inner_mouth(img, covered, mouth, face.teeth_colour)


def inner_gap(landmarks: np.ndarray) -> np.ndarray:
    """(N,) inner-lip gap (px) at the lip centre of rig landmarks (N, 478, ≥2): the lower inner lip's
    distance below the upper one along the face's vertical (0 where the lips touch or press)."""

    p = np.asarray(landmarks, np.float64)[..., :2]
    down = p[:, CHIN] - p[:, 10]
    down /= np.linalg.norm(down, axis=-1, keepdims=True)
    return np.clip(np.einsum("nk,nk->n", p[:, LOWER_LIP_INNER] - p[:, UPPER_LIP_INNER], down), 0.0, None)


def render_take(
    take: Take,
    folder: str | os.PathLike,
    fps: float = FPS,
    seed: int = 0,
    face: rig.Face | None = None,
    engine: TTSEngine | None = None,
) -> Truth:
    """Render ``take`` into ``folder``: ``NAME.mp4``, ``NAME.txt``, ``NAME.truth.npz``; its truth.
    ``engine``: the voice that speaks it (None: one loaded afresh); any engine speaks a phrase the
    same way (its noise is seeded by the phrase), so the take is the same whatever was said before."""

    if fps <= 0:
        raise InputError(f"fps must be > 0, not {fps}")
    face = face or rig.load_face()
    folder = Path(folder)
    rng = np.random.default_rng([seed, *take.name.encode()])
    speech = _speech(take, rng, engine or PiperEngine())
    tracks = take_tracks(take, speech.timing, fps, rng)
    points = posed_shapes(face, tracks["controls"], tracks["angles"], tracks["translation"])
    frames = render_frames(face, points, tracks["angles"], tracks["translation"])
    write_video(folder / f"{take.name}.mp4", frames, fps, speech.audio)
    write_text_atomic(folder / f"{take.name}.txt", " ".join(strip_tags(take.text).split()) + "\n")
    write_text_atomic(folder / f"{take.name}{TIMING_SUFFIX}", json.dumps(speech.timing.to_dict()) + "\n")
    lm = points[:, : rig.N_LANDMARKS]
    truth = Truth(
        fps=fps,
        phones=tracks["phones"],
        angles=tracks["angles"],
        translation=tracks["translation"],
        landmarks=lm,
        controls=tracks["controls"],
        smile=tracks["smile"],
        blink=tracks["controls"][:, rig.C["blink"]],
        expression=tracks["expression"],
        inner_gap=inner_gap(lm),
        timing=speech.timing,
        meta={
            "take": take.name,
            "mouth_width": face.mouth_width,
            "expression_take": take.expression,
            "kind": take.kind,
            "smile_size": take.smile_size,
        },
    )
    truth.save(folder / f"{take.name}{TRUTH_SUFFIX}")
    return truth


# --- a session ------------------------------------------------------------------------------------


def plan_session(
    sentences: Sequence[str],
    *,
    smile: int | None = None,
    smile_after: int | None = None,
    switch: int = 0,
    conversation: bool = True,
) -> list[Take]:
    """The recording protocol over ``sentences``: every sentence neutral; the first ``smile``
    (default: all) also smiling while speaking and the first ``smile_after`` (default: all) smiling
    after speaking, with the three smile sizes in turn; one conversation take (speaking with pauses,
    nods, a shake and a turn) when ``conversation``; then ``switch`` sentences after the smiling ones
    once more, changing expression every :data:`SWITCH_EVERY` words, starting neutral and smiling in
    turn (the thesis saw smiles begin and end while speaking, sec. 3.2.1; here each inside a word, so
    a selection can switch as recorded). The takes are in the order they are rendered; each take's
    sound and motion are its own (seeded by its text and name), so adding takes leaves the others as
    they were."""
    if not sentences:
        raise InputError("the session needs at least one sentence")
    if switch < 0:
        raise InputError(f"switch takes: {switch}; give a number >= 0")
    sizes = tuple(SMILE_SIZES)
    n_s = len(sentences) if smile is None else min(smile, len(sentences))
    n_a = len(sentences) if smile_after is None else min(smile_after, len(sentences))
    takes = [Take(f"s{i:03d}_neutral", s) for i, s in enumerate(sentences)]
    takes += [
        Take(f"s{i:03d}_smile", s, "smile", smile_size=sizes[(i + 1) % 3])
        for i, s in enumerate(sentences[:n_s])
    ]
    takes += [
        Take(f"s{i:03d}_smile_after", s, "smile_after", smile_size=sizes[i % 3], tail=1.4)
        for i, s in enumerate(sentences[:n_a])
    ]
    if conversation:
        a = sentences[0]
        b = sentences[-1] if len(sentences) > 1 else sentences[0]
        text = f'{a} <break time="2500ms"/> {b}'
        gestures = (
            Gesture("nod", 0.2, 0.9, 12.0),
            Gesture("turn", 1.2, 1.6, 7.0),
            Gesture("shake", 3.0, 1.2, 12.0),
            Gesture("nod", 4.6, 0.8, 10.0),
        )
        takes.append(Take("conversation", text, kind="conversation", gestures=gestures, lead=0.6, tail=1.6))
    for k in range(min(switch, len(sentences))):
        i = (n_s + k) % len(sentences)
        n = len(strip_tags(sentences[i]).split())
        edges = list(range(SWITCH_EVERY if k % 2 == 0 else 0, n, SWITCH_EVERY))
        edges += [n] * (len(edges) % 2)
        spans = tuple((a, b if b < n else None) for a, b in zip(edges[::2], edges[1::2], strict=True))
        takes.append(Take(f"s{i:03d}_switch", sentences[i], "smile", smile_size=sizes[(k + 1) % 3], smile_words=spans))
    return takes


def check_session_folder(folder: str | os.PathLike) -> Path:
    """Refuse a session folder that exists and holds files (nothing is overwritten); create it."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise InputError(f"{p}: exists and is not a folder; choose a new folder for the session")
    if p.is_dir() and any(p.iterdir()):
        raise InputError(f"{p}: the folder already holds files; choose an empty or new folder")
    if not p.parent.is_dir():
        raise InputError(f"{p}: the folder {p.parent} does not exist; create it first")
    p.mkdir(exist_ok=True)
    return p


def render_session(
    takes: Sequence[Take],
    folder: str | os.PathLike,
    *,
    fps: float = FPS,
    seed: int = 0,
    progress: bool | Callable[[int, int], None] = False,
) -> Path:
    """Render every take into the empty (or new) ``folder`` and write its manifest; returns it.

    ``progress``: True for a tqdm bar, or a callback ``(done, total)``."""
    names = [t.name for t in takes]
    if len(set(names)) != len(names):
        raise InputError("take names must be unique")
    if not takes:
        raise InputError("the session has no takes")
    out = check_session_folder(folder)
    face = rig.load_face()
    engine = PiperEngine()  # the session's own voice: the same takes in any process
    bar = None
    if progress is True:
        bar = tqdm(total=len(takes), desc="render", unit="take", dynamic_ncols=True)
    lines, timed = [], []
    for k, take in enumerate(takes):
        truth = render_take(take, out, fps=fps, seed=seed, face=face, engine=engine)
        row = {"video": f"{take.name}.mp4", "text": truth.meta.get("text") or _plain(take.text),
               "expression": take.expression, "kind": take.kind}  # fmt: skip
        if take.smile_words:
            row.update(expression=str(truth.expression[0]), changes=label_changes(truth.expression, fps))
        lines.append(json.dumps(row))
        timed.append(json.dumps({**row, "timing": f"{take.name}{TIMING_SUFFIX}"}))
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(k + 1, len(takes))
    if bar is not None:
        bar.close()

    write_text_atomic(out / TIMED_MANIFEST, "\n".join(timed) + "\n")
    manifest = out / MANIFEST
    write_text_atomic(manifest, "\n".join(lines) + "\n")
    return manifest


def _plain(text: str) -> str:

    return " ".join(strip_tags(text).split())


def load_truth(video: str | os.PathLike) -> Truth:
    """The ground truth saved beside a rendered ``video``."""
    v = Path(video)
    return Truth.load(v.with_name(v.stem + TRUTH_SUFFIX))
