"""Head-motion patterns cut from recorded poses (analysis.patterns, thesis sec. 4.1)."""

from __future__ import annotations

import numpy as np
import pytest

from talkinghead.analysis.patterns import (
    Recording,
    Tagged,
    cut,
    extract_patterns,
    parse_motion_tags,
    read_motion_tags,
    semantic_tag,
)
from talkinghead.database.info import info
from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.vision.motion import motion, pose_distance, pose_units

FPS = 25.0
DISTANCE = 500.0


def _poses(rx_deg: np.ndarray, ry_deg: np.ndarray) -> np.ndarray:
    """Poses (F, 6) of a head at 500 mm turning by ``rx_deg`` and ``ry_deg``."""
    n = len(rx_deg)
    return np.column_stack([np.radians(rx_deg), np.radians(ry_deg), np.zeros(n), np.zeros(n), np.zeros(n),
                            np.full(n, DISTANCE)])  # fmt: skip


def _swing(seconds: float, degrees: float, hz: float = 1.5) -> np.ndarray:
    t = np.arange(round(seconds * FPS)) / FPS
    return degrees * np.sin(2 * np.pi * hz * t)


def test_motion_is_the_forward_difference_of_the_poses():
    p = np.outer(np.arange(10.0), [1, 2, 3, 4, 5, 6])
    v, a = motion(p, FPS)
    assert np.allclose(v, [[1, 2, 3, 4, 5, 6]] * 10 * np.array(FPS))  # Eq. 4.2–4.4, 4.8–4.10
    assert np.allclose(a, 0.0)  # Eq. 4.5–4.7, 4.11–4.13
    assert motion(p[:1], FPS)[0].shape == (1, 6)


def test_units_weigh_a_degree_like_a_hundredth_of_the_distance():
    one_degree = pose_units(_poses(np.array([1.0]), np.array([0.0])), DISTANCE)
    five_mm = pose_units(np.array([[0, 0, 0, 5.0, 0, DISTANCE]]), DISTANCE)
    still = pose_units(_poses(np.array([0.0]), np.array([0.0])), DISTANCE)
    assert pose_distance(one_degree, still)[0] == pytest.approx(1.0)
    assert pose_distance(five_mm, still)[0] == pytest.approx(1.0)
    with pytest.raises(InputError):
        pose_units(np.zeros((3, 5)), DISTANCE)


def test_nods_and_shakes_are_told_by_their_dominant_swing():
    n = round(2 * FPS)
    nod = pose_units(_poses(_swing(2, 8), np.zeros(n)), DISTANCE)
    shake = pose_units(_poses(np.zeros(n), _swing(2, 8)), DISTANCE)
    turn = pose_units(_poses(np.zeros(n), np.linspace(0, 30, n)), DISTANCE)  # one way only: no shake
    assert semantic_tag(nod) == "nod" and semantic_tag(shake) == "shake" and semantic_tag(turn) is None


def test_a_pattern_returns_to_the_pose_it_started_from():
    excursion = np.r_[np.zeros(10), np.linspace(0, 20, 40), np.linspace(20, 0, 40), np.zeros(60)]
    units = pose_units(_poses(np.zeros(len(excursion)), excursion), DISTANCE)
    (start, stop), *_ = cut(units, units[0], FPS)
    assert start == 0 and stop - start >= FPS  # at least a second
    assert pose_distance(units[stop - 1], units[start]) <= 4.0
    assert stop - start <= len(units)


def test_extracted_patterns_carry_the_tags_of_table_4_1():
    still = np.zeros(round(1.5 * FPS))
    rx = np.r_[still, _swing(3, 8), still, np.zeros(round(3 * FPS)), still, np.zeros(round(4 * FPS)), still]
    ry = np.r_[still, np.zeros(round(3 * FPS)), still, _swing(3, 8), still, _swing(4, 6, hz=0.25), still]
    voiced = np.zeros(len(rx), bool)
    voiced[-round(5.5 * FPS) :] = True  # the slow last excursion is spoken
    rec = Recording("take", _poses(rx, ry), np.ones(len(rx), bool), voiced)
    cols = extract_patterns([rec], FPS)
    tags = set(cols["tag"])
    assert {"nod", "shake", "speaking", "start", "end"} <= tags, cols["tag"]
    assert all(0 <= a < b <= len(rx) for a, b in zip(cols["start"], cols["end"], strict=True))
    speed = dict(zip(cols["tag"], cols["mean_speed_r"], strict=False))
    assert speed["nod"] > 20 and speed["shake"] > 20 and speed["start"] < 1  # degrees per second
    # a recording without a face gives none; a bad frame rate is refused
    blind = Recording("blind", rec.poses, np.zeros(len(rx), bool), voiced)
    assert extract_patterns([blind], FPS)["tag"] == []
    with pytest.raises(InputError):
        extract_patterns([rec], float("nan"))


def test_a_built_database_lists_its_patterns(grid4_speaker):
    speaker = open_speaker(grid4_speaker)
    listed = info(speaker)["head_motion_patterns"]
    assert listed and sum(p["count"] for p in listed.values()) == speaker.patterns().num_rows
    t = speaker.patterns().to_pydict()
    names = {u for u in speaker.utterances}
    assert set(t["utterance"]) <= names and "speaking" in listed  # GRID s1 reads: speaking patterns


def test_motion_sidecars_are_read_clipped_to_the_span_and_checked(tmp_path):
    text = "# start end tag\n0.5 2.0 nod\n3.0 9.0 speaking  # runs past the span\n"
    assert parse_motion_tags(text, "x") == [Tagged(0.5, 2.0, "nod"), Tagged(3.0, 9.0, "speaking")]
    assert parse_motion_tags(text, "x", start=1.0, end=4.0) == [Tagged(0.0, 1.0, "nod"), Tagged(2.0, 3.0, "speaking")]
    for bad, said in (("1 0.5 nod", "x:1"), ("0 1", "x:1"), ("0 1 wave", "unknown tag 'wave'"), ("a b nod", "x:1")):
        with pytest.raises(InputError, match=said):
            parse_motion_tags(bad, "x")
    video = tmp_path / "take.mp4"
    assert read_motion_tags(video) is None
    (tmp_path / "take.motion.tsv").write_text("0 1 shake\n")
    assert read_motion_tags(video) == [Tagged(0.0, 1.0, "shake")]


def test_a_build_takes_the_patterns_a_sidecar_tags(tmp_path):
    from conftest import grid_clip_folder
    from talkinghead.analysis.build import build_speaker
    from talkinghead.analysis.settings import BuildSettings
    from talkinghead.cli import main

    rec = grid_clip_folder(tmp_path, ["bbaf2n", "bbaf5a"])
    (rec / "bbaf2n.motion.tsv").write_text("0.2 1.4 nod\n")
    settings = BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16)
    build_speaker([rec], tmp_path / "spk", settings=settings, workers=1, progress=False)
    speaker = open_speaker(tmp_path / "spk")
    t = speaker.patterns().to_pydict()
    tagged = [(tag, a, b) for tag, u, a, b in zip(t["tag"], t["utterance"], t["start"], t["end"], strict=True)
              if u == "bbaf2n"]  # fmt: skip
    assert tagged == [("nod", 5, 35)]  # 25 fps; the other clip's patterns are cut from its poses
    assert any(u == "bbaf5a" for u in t["utterance"])
    # a bad sidecar stops the build before any work, naming its line
    (rec / "bbaf2n.motion.tsv").write_text("0.2 1.4 wave\n")
    assert main(["build", str(rec), "-o", str(tmp_path / "spk2")]) == 2
    assert not (tmp_path / "spk2").exists() and not (tmp_path / ".spk2.work").exists()
