"""The recording protocol of the thesis as a session plan, written as a manifest ``build`` reads.

Sec. 3.1: every sentence is recorded three times — neutral, smiling while speaking, and smiling
after speaking — so the database holds neutral and smiling mouths of the same phone contexts and
the transitions between them. Sec. 4.1: a conversation with natural head motion supplies the
head-motion patterns — speaking, listening and idle stretches, plus nods and shakes.

A plan is a ``.jsonl`` file, one take per line, in the manifest format of
:mod:`talkinghead.analysis.recordings` plus two fields for the speaker (``instruction``, and
``seconds``: how long the page records). Video paths are file names inside the session folder, so
the session folder's own manifest can be built as soon as takes exist.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from talkinghead.analysis.recordings import EXPRESSIONS, KINDS, MANIFEST_FIELDS, STUDIO_FIELDS
from talkinghead.errors import InputError
from talkinghead.files import check_output_path, jsonl_rows, write_text_atomic
from talkinghead.speech.text import normalize_words
from talkinghead.studio.corpus import SENTENCES
from talkinghead.studio.coverage import measure, sentence_phones, viseme_pairs

DEFAULT_SENTENCES = 150
"""The thesis' expressive corpus had 150 sentences (sec. 3.1)."""

INSTRUCTIONS = {
    "neutral": "Read the sentence aloud with a neutral face.",
    "smile": "Smile while you read the sentence aloud; keep smiling to the end.",
    "smile_after": "Read the sentence with a neutral face, then smile when you finish and hold the smile.",
}
SMILE_HOLD = 2.5
"""Extra seconds recorded after a sentence read with ``smile_after``, for the smile."""
LEAD_IN, TAIL, SECONDS_PER_WORD = 1.0, 1.0, 0.45


@dataclass(frozen=True)
class Take:
    """One take of a session: what the speaker does, and where the recording goes."""

    id: str
    video: str  # file name inside the session folder
    text: str | None  # the transcript; None for free conversation
    expression: str
    kind: str
    instruction: str
    seconds: float

    def to_json(self) -> str:
        row = asdict(self)
        row["audio"] = None
        return json.dumps(row, ensure_ascii=False)


@dataclass(frozen=True)
class ConversationPart:
    """A head-motion pattern type of sec. 4.1 and how a speaker produces it."""

    motion: str
    count: int
    seconds: float
    instruction: str


CONVERSATION: tuple[ConversationPart, ...] = (
    ConversationPart(
        "speaking",
        3,
        40.0,
        "Talk freely to someone beside the camera about a topic of your choice (your day, a trip, a "
        "hobby). Move your head as you naturally would.",
    ),
    ConversationPart(
        "listening",
        2,
        30.0,
        "Listen to someone talking to you (or imagine it). Do not speak; react as a listener does.",
    ),
    ConversationPart("idle", 2, 20.0, "Relax and look at the camera without speaking, as if waiting."),
    ConversationPart("nod", 2, 6.0, "Nod as if agreeing, then look straight at the camera again."),
    ConversationPart(
        "shake", 2, 6.0, "Shake your head as if saying no, then look straight at the camera again."
    ),
)
"""The conversation part: speaking, listening and idle patterns, nods and shakes (sec. 4.1)."""


def take_seconds(text: str, expression: str) -> float:
    """How long to record a sentence: a lead-in, ~0.45 s a word, a tail, and the smile after."""
    words = len(normalize_words(text))
    extra = SMILE_HOLD if expression == "smile_after" else 0.0
    return round(LEAD_IN + SECONDS_PER_WORD * words + TAIL + extra, 1)


_PAIR_WEIGHTS = (1.0, 0.1, 0.01)
_PHONE_WEIGHT = 10.0


def _gain(phones: set[str], pairs: list[tuple[int, int]], have_phones: set[str],
          have_pairs: dict[tuple[int, int], int]) -> float:  # fmt: skip
    """What a sentence adds to the coverage so far (see :func:`choose_sentences`)."""
    score = _PHONE_WEIGHT * len(phones - have_phones)
    seen: dict[tuple[int, int], int] = {}
    for p in pairs:
        k = have_pairs.get(p, 0) + seen.get(p, 0)
        seen[p] = seen.get(p, 0) + 1
        if k < len(_PAIR_WEIGHTS):
            score += _PAIR_WEIGHTS[k]
    return score


def choose_sentences(
    n: int,
    sentences: Sequence[str] = SENTENCES,
    *,
    have_phones: Iterable[str] = (),
    have_pairs: Mapping[tuple[int, int], int] | None = None,
) -> list[int]:
    """Indices of ``n`` sentences chosen greedily for coverage, in the order chosen.

    Each step takes the sentence that adds the most: a new phone counts 10, a viseme pair's first
    occurrence 1, its second 0.1 and third 0.01 (more examples of a transition give the unit
    selection a choice); ties go to the shorter sentence, then to the earlier one. ``have_phones``
    and ``have_pairs`` (pair → count) are what is recorded already (a speaker database's), so the
    sentences chosen fill its gaps.
    """
    if not 1 <= n <= len(sentences):
        raise InputError(f"-n {n}: choose between 1 and {len(sentences)} sentences (the corpus size)")
    seqs = [sentence_phones(s) for s in sentences]
    phone_sets = [set(q) for q in seqs]
    pair_lists = [viseme_pairs(q) for q in seqs]
    have_phones = set(have_phones)
    have_pairs = dict(have_pairs or {})
    left = set(range(len(sentences)))
    chosen: list[int] = []
    for _ in range(n):
        scores = {i: (_gain(phone_sets[i], pair_lists[i], have_phones, have_pairs), -len(seqs[i]), -i)
                  for i in left}  # fmt: skip
        best = max(scores, key=scores.__getitem__)
        left.discard(best)
        chosen.append(best)
        have_phones |= phone_sets[best]
        for p in pair_lists[best]:
            have_pairs[p] = have_pairs.get(p, 0) + 1
    return chosen


def speech_takes(indices: Sequence[int], sentences: Sequence[str] = SENTENCES) -> list[Take]:
    """Three takes per sentence, in three blocks: all neutral, all smiling, all smiling after."""
    takes = []
    for expression in EXPRESSIONS:
        for i in indices:
            text = sentences[i]
            tid = f"s{i + 1:03d}-{expression.replace('_', '-')}"
            takes.append(
                Take(tid, f"{tid}.mp4", text, expression, "speech", INSTRUCTIONS[expression],
                     take_seconds(text, expression))
            )  # fmt: skip
    return takes


def conversation_takes(parts: Sequence[ConversationPart] = CONVERSATION) -> list[Take]:
    """The conversation part: one take per pattern, neutral, without transcript."""
    takes = []
    for part in parts:
        for k in range(1, part.count + 1):
            tid = f"conversation-{part.motion}-{k}"
            takes.append(
                Take(tid, f"{tid}.mp4", None, "neutral", "conversation", part.instruction, part.seconds)
            )
    return takes


def make_plan(n: int = DEFAULT_SENTENCES, conversation: bool = True) -> list[Take]:
    """The session: ``n`` sentences chosen for coverage, three takes each, then the conversation."""
    takes = speech_takes(sorted(choose_sentences(n)))
    return takes + (conversation_takes() if conversation else [])


def plan_text(takes: Sequence[Take]) -> str:
    """The plan as ``.jsonl`` text."""
    return "".join(t.to_json() + "\n" for t in takes)


def write_plan(takes: Sequence[Take], path: str | Path) -> Path:
    """Write the plan atomically; returns the path."""
    p = check_output_path(path)
    if p.suffix != ".jsonl":
        raise InputError(f"{p}: a plan is a manifest; give it the .jsonl suffix so build reads it")
    write_text_atomic(p, plan_text(takes))
    return p


PLAN_FIELDS = frozenset(MANIFEST_FIELDS | STUDIO_FIELDS)
_REQUIRED = ("id", "video", "expression", "kind", "instruction", "seconds")


def _take_from_row(row: object, where: str) -> Take:
    if not isinstance(row, dict):
        raise InputError(f"{where}: each line must be a JSON object (a take)")
    unknown = sorted(set(row) - PLAN_FIELDS)
    if unknown:
        raise InputError(f"{where}: unknown fields {unknown}; a plan line may have {sorted(PLAN_FIELDS)}")
    missing = [f for f in _REQUIRED if row.get(f) in (None, "")]
    if missing:
        raise InputError(f"{where}: missing {missing}; write plans with 'talkinghead studio plan'")
    if row.get("audio") is not None:
        raise InputError(f"{where}: 'audio' must be null: the page records sound into the video")
    for f in ("id", "video", "instruction"):
        if not isinstance(row[f], str):
            raise InputError(f"{where}: {f!r} must be a string")
    if Path(row["video"]).name != row["video"] or not row["video"].endswith(".mp4"):
        raise InputError(
            f"{where}: 'video' must be a file name ending .mp4 (no folders), got {row['video']!r}"
        )
    if row["expression"] not in EXPRESSIONS:
        raise InputError(f"{where}: expression {row['expression']!r} is not one of {', '.join(EXPRESSIONS)}")
    if row["kind"] not in KINDS:
        raise InputError(f"{where}: kind {row['kind']!r} is not one of {', '.join(KINDS)}")
    text = row.get("text")
    if text is not None and (not isinstance(text, str) or not text.strip()):
        raise InputError(f"{where}: 'text' must be the sentence to read (or null for free speech)")
    if row["kind"] == "speech" and text is None:
        raise InputError(f"{where}: a speech take needs its sentence in 'text'")
    seconds = row["seconds"]
    if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not 0.5 <= seconds <= 600:
        raise InputError(f"{where}: 'seconds' must be a number of seconds within 0.5..600")
    return Take(row["id"], row["video"], text, row["expression"], row["kind"], row["instruction"],
                float(seconds))  # fmt: skip


def read_plan(path: str | Path) -> list[Take]:
    """Read and check a plan: unknown fields, bad values and duplicate takes are refused by line."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such plan; write one with 'talkinghead studio plan -o {p.name}'")
    takes: list[Take] = []
    ids: set[str] = set()
    videos: set[str] = set()
    for where, row in jsonl_rows(p, "a plan has one take per line"):
        take = _take_from_row(row, where)
        if take.id in ids or take.video.lower() in videos:
            raise InputError(f"{where}: take {take.id!r} ({take.video}) appears twice")
        ids.add(take.id)
        videos.add(take.video.lower())
        takes.append(take)
    if not takes:
        raise InputError(f"{p}: the plan has no takes")
    return takes


def plan_sentences(takes: Sequence[Take]) -> list[str]:
    """The distinct sentences of a plan's speech takes, in order."""
    return list(dict.fromkeys(t.text for t in takes if t.kind == "speech" and t.text))


def plan_minutes(takes: Sequence[Take]) -> float:
    """Total recording time of a plan in minutes (without pauses between takes)."""
    return math.fsum(t.seconds for t in takes) / 60.0


def plan_coverage(takes: Sequence[Take]):
    """Coverage of a plan's sentences (see :func:`talkinghead.studio.coverage.measure`)."""
    return measure(plan_sentences(takes))
