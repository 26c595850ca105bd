"""Automatic expression labels (models.smiles, analysis.expressions, ``build --expressions``): the
detector's stretches and thresholds on made-up lips, its agreement with the default speaker's labelled
takes (trained on them, and with them hidden), the build's modes and what ``info`` says of them, on
real recordings."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import data_path
from talkinghead.analysis.expressions import (
    AUTO,
    CHANGING,
    UNLABELLED,
    frame_expressions,
    label_frames,
    segments_of,
    source_expression,
)
from talkinghead.analysis.recordings import discover
from talkinghead.cli import main
from talkinghead.database.info import info
from talkinghead.database.layout import SMILE_INTENSITY
from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.models.smiles import (
    LipFeatures,
    corner_raise,
    detect_smiles,
    frame_ranges,
    stretches,
)
from talkinghead.speech.timing import Segment, Timing
from talkinghead.studio.default import open_default_speaker
from talkinghead.vision.geometry import LipGeometry

FPS = 25.0


def speaking(n: int, seed: int = 0, smile: np.ndarray | None = None) -> LipFeatures:
    """Made-up lips of a speaker: visemes a few frames each, heights and widths that follow them, and
    where ``smile`` (0–1 per frame) is, a mouth 8 px wider with corners 3 px higher at equal height."""
    rng = np.random.default_rng(seed)
    viseme = np.repeat(rng.integers(1, 23, n // 4 + 1), 4)[:n]
    outer = 20 + 1.5 * (viseme % 5) + rng.normal(0, 1, n)
    inner = np.maximum(0, outer - 18 + rng.normal(0, 1, n))
    s = np.zeros(n) if smile is None else smile
    width = 60 - 0.4 * (viseme % 7) + 0.3 * outer + rng.normal(0, 1.2, n) + 8 * s
    raise_ = 0.2 * outer + rng.normal(0, 0.6, n) + 3 * s
    return LipFeatures(width, outer, inner, raise_, viseme, rng.normal(0, 1, (n, 4)))


def test_a_speaker_who_never_smiles_gets_no_smile():
    n = 40 * int(FPS)
    r = detect_smiles(speaking(n), np.ones(n, bool), np.zeros(n, int), FPS)
    assert r.method == "unsupervised" and not r.smile.any()
    assert r.intensity.dtype == np.float32 and r.intensity.min() >= 0 and r.intensity.max() < 0.6


def test_a_smile_while_speaking_is_found_in_one_stretch_with_its_intensity():
    n = 40 * int(FPS)
    level = np.zeros(n)
    level[400:550] = 1.0  # 6 s smiling, in the middle of 40 s of speech
    r = detect_smiles(speaking(n, 1, level), np.ones(n, bool), np.zeros(n, int), FPS)
    ranges = frame_ranges(r.smile, np.arange(n))
    assert len(ranges) == 1
    a, b = ranges[0]
    assert abs(a - 400) <= 8 and abs(b - 549) <= 8
    assert r.method == "self-trained", "the smiles found train the discriminant"
    assert r.intensity[420:530].mean() > 0.7 and r.intensity[:350].mean() < 0.2


def test_a_single_short_smile_in_a_long_recording_is_left_neutral_but_measured():
    n = 150 * int(FPS)
    level = np.zeros(n)
    level[1000:1018] = 1.0  # 0.7 s (with the smoothing 1.2 s, under 1 % of the frames)
    r = detect_smiles(speaking(n, 4, level), np.ones(n, bool), np.zeros(n, int), FPS)
    assert not r.smile.any() and r.dropped >= 12 and r.summary()["dropped_frames"] == r.dropped
    assert r.intensity[1004:1014].mean() > 0.5


def test_a_turned_head_is_not_judged():
    """A wide mouth while the head is turned 50° (the normalized view of a profile) is no smile."""
    n = 40 * int(FPS)
    level = np.zeros(n)
    level[400:550] = 1.0
    pose = np.zeros((n, 6))
    pose[400:550, 1] = np.radians(50)
    r = detect_smiles(speaking(n, 1, level), np.ones(n, bool), np.zeros(n, int), FPS, pose=pose)
    assert not r.smile.any()
    with pytest.raises(InputError, match="pose must be"):
        detect_smiles(speaking(n), np.ones(n, bool), np.zeros(n, int), FPS, pose=pose[:, :3])


def test_the_labelled_takes_train_the_detector_and_it_finds_the_unlabelled_smile():
    n = 40 * int(FPS)
    level = np.zeros(n)
    level[100:300] = 1.0  # a labelled smiling take
    level[700:800] = 1.0  # a smile in footage nobody labelled
    labels = np.full(n, UNLABELLED, dtype=object)
    labels[:300] = np.where(level[:300] > 0, "smile", "neutral")
    segments = np.r_[np.zeros(300, int), np.ones(n - 300, int)]
    r = detect_smiles(speaking(n, 2, level), np.ones(n, bool), segments, FPS, labels.astype(str))
    assert r.method == "supervised"
    assert (r.smile[:300] == (level[:300] > 0)).mean() > 0.95
    assert r.smile[710:790].all() and not r.smile[320:680].any()


def test_too_little_footage_is_all_neutral_and_bad_inputs_are_refused():
    n = 10 * int(FPS)  # under the 20 s the neutral mouth needs
    r = detect_smiles(speaking(n), np.ones(n, bool), np.zeros(n, int), FPS)
    assert r.method == "none" and not r.smile.any() and not r.intensity.any()
    with pytest.raises(InputError, match="rows like the features"):
        detect_smiles(speaking(n), np.ones(n - 1, bool), np.zeros(n, int), FPS)
    with pytest.raises(InputError, match="fps must be positive"):
        detect_smiles(speaking(n), np.ones(n, bool), np.zeros(n, int), 0.0)
    with pytest.raises(InputError, match="raise_ has"):
        LipFeatures(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(2), np.ones(3), np.zeros((3, 1)))


def test_stretches_follow_hysteresis_and_drop_short_smiles_and_gaps():
    score = np.zeros(60)
    score[10:30] = 4.0  # a smile
    score[18:21] = 2.5  # dips, but stays above the leave threshold
    score[33:35] = 1.0  # below it for two frames only: a gap closed
    score[30:33] = 4.0
    score[50:52] = 5.0  # too short
    smile = stretches(score, np.zeros(60, int), enter=3.0, leave=2.0, shortest=5)
    assert frame_ranges(smile, np.arange(60)) == [(10, 32)]
    two = stretches(np.r_[score[:40], score[:40]], np.repeat([0, 1], 40), 3.0, 2.0, 5)
    assert frame_ranges(two, np.r_[np.arange(40), np.arange(40)]) == [(10, 32), (10, 32)]


def test_segments_are_cut_where_the_recording_or_its_frames_change():
    seg = segments_of(["a", "a", "a", "a", "b", "b"], np.array([0, 1, 2, 5, 0, 1]))
    assert seg.tolist() == [0, 0, 0, 1, 2, 2]


def test_labels_per_mode_and_what_speaker_json_says():
    timing = Timing(2.0, (Segment("hello", 0.0, 1.0),), (Segment("sil", 0.0, 2.0),))
    assert (frame_expressions(None, timing, 4, 2.0) == UNLABELLED).all()
    assert frame_expressions("smile_after", timing, 4, 2.0).tolist() == [
        "neutral",
        "neutral",
        "smile",
        "smile",
    ]
    assert [source_expression(e, m) for e, m in ((None, "auto"), (None, "manifest"), ("smile", "neutral"),
                                                 ("smile", "auto"))] == [AUTO, "neutral", "neutral", "smile"]  # fmt: skip
    changes = ((1.0, "smile"),)
    assert [source_expression("neutral", m, changes) for m in ("auto", "manifest", "neutral")] == [CHANGING, CHANGING, "neutral"]
    n = 40 * int(FPS)
    level = np.zeros(n)
    level[600:700] = 1.0
    level[50:150] = 1.0
    f = speaking(n, 3, level)
    given = np.where(np.arange(n) < 200, "neutral", UNLABELLED)  # a take said to be neutral, smiling
    geometry = LipGeometry(f.width, f.outer, f.inner)
    lm = np.zeros((n, 20, 2))
    lm[:, 3, 1] = lm[:, 9, 1] = f.raise_  # corners at 0: the raise is the centres' mean height
    args = (geometry, lm, f.viseme, f.pca, np.ones(n, bool), np.zeros(n, int), FPS)
    auto = label_frames(given, "auto", *args)
    assert np.allclose(corner_raise(lm), f.raise_)
    assert (auto.expression[:200] == "neutral").all(), "a manifest's label wins"
    assert (auto.expression[610:690] == "smile").all() and (auto.expression[200:580] == "neutral").all()
    assert auto.intensity[60:140].mean() > 0.5, "the intensity is measured on labelled takes too"
    assert (label_frames(given, "manifest", *args).expression == "neutral").all()
    everyone = label_frames(np.where(given == "neutral", "smile", given), "neutral", *args)
    assert (everyone.expression == "neutral").all() and not everyone.auto_rows.any()
    summary = auto.summary(np.full(n, "u"), np.arange(n))
    assert summary["mode"] == "auto" and summary["detected"]["u"][0][0] > 590


def test_manifest_rows_without_an_expression_are_unlabelled(tmp_path):
    rows = [{"video": "a.mp4", "text": "x"}, {"video": "b.mp4", "text": "y", "expression": "smile"}]
    (tmp_path / "m.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert [r.expression for r in discover([tmp_path / "m.jsonl"])] == [None, "smile"]


@pytest.fixture(scope="module")
def default_speaker():
    return open_default_speaker(progress=False)


def _features(db) -> tuple[LipFeatures, np.ndarray]:
    f = db.frames
    source = {s.utterance: s.source for s in db.meta.sources}
    feats = LipFeatures(
        f.mouth_width, f.outer_height, f.inner_height, corner_raise(f.landmarks), f.viseme, f.pca
    )
    return feats, segments_of([source[u] for u in f.utterance], f.frame)


def test_on_the_default_speaker_both_detectors_agree_with_the_labelled_takes(default_speaker):
    """Its takes are labelled (neutral, smiling while speaking, smiling after): the detector trained on
    them, and the one that never saw them, call their frames as the labels do."""
    f = default_speaker.frames
    feats, segments = _features(default_speaker)
    truth = f.expression == "smile"
    kind = np.array([u.split("_", 1)[1] if "_" in u else u for u in f.utterance])
    # unsupervised, the small smiles (0.35 of the actor's) after speaking stay under the threshold
    least = {"supervised": dict.fromkeys(("neutral", "smile", "smile_after", "conversation"), 0.95),
             "unsupervised": {"neutral": 0.95, "smile": 0.9, "smile_after": 0.7, "conversation": 0.95}}  # fmt: skip
    for labels, method in ((f.expression, "supervised"), (None, "unsupervised")):
        r = detect_smiles(feats, f.valid, segments, default_speaker.fps, labels, f.pose)
        assert r.method == method or (method == "unsupervised" and r.method == "self-trained")
        for k, share in least[method].items():
            m = f.valid & (kind == k)
            assert (r.smile[m] == truth[m]).mean() >= share, (method, k)


def test_the_default_speaker_stores_every_frames_smile_intensity(default_speaker):
    f = default_speaker.frames
    assert f.smile_intensity is not None and f.smile_intensity.shape == (len(f),)
    summary = info(default_speaker)
    assert summary["expression_detector"]["detector"]["method"] == "supervised"
    assert summary["expression_sources"] == {"neutral": 11, "smile": 4, "smile_after": 4, CHANGING: 8}
    assert summary["smile_intensity"]["smile"] > 0.5 > summary["smile_intensity"]["neutral"]


def test_a_short_unlabelled_build_is_neutral_and_says_so(grid4_speaker: Path, capsys):
    """GRID4 (12 s of a man reading, no labels): too little for the unsupervised detector, all neutral."""
    summary = info(open_speaker(grid4_speaker))
    assert summary["expressions"] == {"neutral": summary["frames"]}
    assert summary["expression_sources"] == {AUTO: 4}
    assert summary["expression_detector"]["detector"]["method"] == "none"
    assert main(["info", str(grid4_speaker)]) == 0
    assert "frames per expression {'neutral':" in capsys.readouterr().out


def test_an_older_database_without_intensities_still_opens(grid4_speaker: Path, tmp_path: Path):
    db = Path(shutil.copytree(grid4_speaker, tmp_path / "old"))
    t = pq.read_table(db / "frames.parquet")
    pq.write_table(t.drop_columns([SMILE_INTENSITY]), db / "frames.parquet")
    meta = json.loads((db / "speaker.json").read_text())
    del meta["analysis"]["expressions"]
    (db / "speaker.json").write_text(json.dumps(meta))
    old = open_speaker(db)
    assert old.frames.smile_intensity is None
    assert info(old)["smile_intensity"] is None and info(old)["expression_detector"] is None


def test_build_refuses_an_unknown_expression_mode_before_any_work(tmp_path: Path, capsys):
    rec = data_path("grid_s1", "dev")
    assert main(["build", str(rec), "-o", str(tmp_path / "spk"), "--expressions", "bogus"]) == 2
    err = capsys.readouterr().err
    assert "expressions 'bogus': choose one of auto, manifest, neutral" in err
    assert not (tmp_path / "spk").exists() and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_andrew_smiles_in_the_first_clip_and_not_in_the_second(tmp_path: Path):
    """Real, unlabelled speeches (HDTF andrew_clip_1 and _2, 52 s): the two broad smiles of the first
    clip (about 7.4–8.0 s and 12–13 s) are found, the second clip (serious) has none. Clip 1 alone
    (25 s, smiling much of the time) is not enough: its smiles become the baseline."""
    rec = tmp_path / "rec"
    rec.mkdir()
    for clip in ("andrew_clip_1", "andrew_clip_2"):
        for suffix in (".mp4", ".wav"):
            (rec / f"{clip}{suffix}").symlink_to(data_path("hdtf", f"{clip}{suffix}"))
    assert main(["build", str(rec), "-o", str(tmp_path / "spk"), "--workers", "2"]) == 0
    detected = info(open_speaker(tmp_path / "spk"))["expression_detector"]["detected"]
    first = [r for u, rs in detected.items() if u.startswith("andrew_clip_1") for r in rs]
    assert any(a <= 230 <= b for a, b in first) and any(a <= 375 <= b for a, b in first), first
    assert not [r for u, rs in detected.items() if u.startswith("andrew_clip_2") for r in rs]
