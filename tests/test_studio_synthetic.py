"""The synthetic actor (studio.rig, warp, inner_mouth, trajectories, synthetic): geometry, timing,
rendered takes measured by the project's own analysis, and (slow) a session through the real build."""

from __future__ import annotations

import json

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.speech.timing import Segment, Timing
from talkinghead.studio import rig
from talkinghead.studio.recovery import OPEN_VOWELS
from talkinghead.studio.trajectories import (
    PRESS,
    articulation,
    blink_track,
    head_motion,
    smile_track,
)

SENTENCE = "Bob may pay me a big bag of apples."


@pytest.fixture(scope="module")
def face() -> rig.Face:
    return rig.load_face()


# --- rig geometry ---------------------------------------------------------------------------------


def test_zero_controls_give_the_rest_shape_with_pressed_lips(face):
    from talkinghead.studio.synthetic import inner_gap

    zero = rig.shapes(face, np.zeros((1, len(rig.CONTROLS))))[0]
    assert np.allclose(zero, face.rest)
    assert inner_gap(zero[None, : rig.N_LANDMARKS])[0] == 0.0  # closed at rest
    # the rest is the photo with its smile removed: the mouth is narrower than the photo's
    width = np.linalg.norm(zero[291, :2] - zero[61, :2])
    assert width < 0.95 * np.linalg.norm(face.photo[291, :2] - face.photo[61, :2])


def test_lip_controls_open_the_mouth_by_exactly_their_sum(face):
    from talkinghead.studio.synthetic import inner_gap

    c = np.zeros((3, len(rig.CONTROLS)))
    c[:, rig.C["upper"]] = [0.0, 0.03, 0.06]
    c[:, rig.C["lower"]] = [0.0, 0.07 + PRESS, 0.14 + PRESS]
    c[:, rig.C["jaw"]] = [0.2, 0.1, 0.2]  # the jaw alone does not part the lips
    gaps = inner_gap(rig.shapes(face, c)[:, : rig.N_LANDMARKS])
    assert gaps[0] == 0.0
    assert gaps[1:] == pytest.approx(np.array([0.1, 0.2]) * face.mouth_width, rel=0.02)


def test_pose_points_define_the_pose_and_rigid_points_ignore_the_mouth(face):
    from talkinghead.vision.landmarks import RIGID
    from talkinghead.vision.rigid import matrix_to_euler, similarity_fit

    c = np.zeros((1, len(rig.CONTROLS)))
    c[0, [rig.C["jaw"], rig.C["smile"], rig.C["round"], rig.C["spread"]]] = (0.3, 1.0, 1.0, 0.2)
    moved = rig.shapes(face, c)[0]
    assert np.allclose(moved[RIGID], face.rest[RIGID])  # the pose is carried by rigid points only
    angles = np.radians([[4.0, -7.0, 2.0]])
    posed = rig.pose_points(moved[None], angles, np.array([[3.0, -2.0, 0.0]]), face.pivot)[0]
    scale, rot, _ = similarity_fit(face.rest[RIGID], posed[None, RIGID])
    assert scale[0] == pytest.approx(1.0, abs=1e-6)
    assert np.degrees(matrix_to_euler(rot[0])) == pytest.approx([4.0, -7.0, 2.0], abs=1e-6)


def test_warp_with_the_photo_mesh_is_the_identity(face):
    from talkinghead.studio.warp import Warper

    w = Warper(face.image, face.source_vertices, face.triangles)
    out, covered = w.warp(face.source_vertices)
    inner = covered.copy()
    inner[:2], inner[-2:], inner[:, :2], inner[:, -2:] = False, False, False, False
    diff = np.abs(out.astype(int) - face.image.astype(int))[inner]
    assert covered.mean() > 0.98  # everything but the photo's mouth opening
    assert np.percentile(diff, 99) <= 2


def test_warp_refuses_wrong_vertices(face):
    from talkinghead.studio.warp import Warper

    w = Warper(face.image, face.source_vertices, face.triangles)
    with pytest.raises(InputError):
        w.warp(face.source_vertices[:10])


# --- trajectories ---------------------------------------------------------------------------------


def _timing(labels_durations):
    phones, t = [], 0.0
    for label, d in labels_durations:
        phones.append(Segment(label, t, t + d))
        t += d
    return Timing(t, (Segment("w", 0.1, t - 0.1),), tuple(phones))


def test_bilabials_close_and_open_vowels_open_whatever_the_neighbours():
    timing = _timing(
        [
            ("sil", 0.2),
            ("aa", 0.12),
            ("b", 0.04),
            ("aa", 0.1),
            ("m", 0.05),
            ("ae", 0.15),
            ("p", 0.06),
            ("iy", 0.1),
            ("sil", 0.2),
        ]
    )
    mids = np.array([0.5 * (p.start + p.end) for p in timing.phones])
    c = articulation(timing, mids, smile=np.full(len(mids), 1.0))
    gap = c[:, rig.C["upper"]] + c[:, rig.C["lower"]] - PRESS
    labels = [p.label for p in timing.phones]
    for label, g in zip(labels, gap, strict=True):
        if label in ("p", "b", "m"):
            assert g <= 0.0, label
        elif label in ("aa", "ae"):
            assert g > 0.1, label


def test_smile_blink_and_head_tracks():
    t = np.arange(200) / 25.0
    after = smile_track(t, "smile_after", 0.65, speech_end=4.0)
    assert after[t < 4.0].max() == 0.0 and after[-1] == pytest.approx(0.65)
    assert smile_track(t, "neutral", 1.0, 4.0).max() == 0.0
    blinks = blink_track(t, np.random.default_rng(1))
    assert blinks.max() > 0.9 and (blinks == 0).mean() > 0.8
    angles, shift = head_motion(t, np.random.default_rng(1))
    assert angles.shape == (200, 3) and shift.shape == (200, 3)
    assert 0.3 < np.abs(angles).max() < 6.0  # an idle sway, degrees
    with pytest.raises(InputError):
        from talkinghead.studio.trajectories import Gesture

        head_motion(t, np.random.default_rng(1), gestures=(Gesture("wave", 0, 1, 3),))


# --- a rendered take ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def take(tmp_path_factory, face):
    from talkinghead.studio.synthetic import Take, render_take

    folder = tmp_path_factory.mktemp("take")
    truth = render_take(Take("t1", SENTENCE, "smile_after", smile_size="large", tail=1.0), folder, face=face)
    return folder, truth


def test_take_files_and_truth(take):
    from talkinghead.speech.audio import load_audio
    from talkinghead.studio.synthetic import load_truth
    from talkinghead.vision.video import probe

    folder, truth = take
    info = probe(folder / "t1.mp4")
    assert info.has_audio and (info.width, info.height) == (320, 352) and info.fps == 25
    audio = load_audio(folder / "t1.mp4")
    assert abs(audio.duration - truth.timing.duration) < 0.1
    assert (folder / "t1.txt").read_text().strip() == SENTENCE
    again = load_truth(folder / "t1.mp4")
    assert len(again) == len(truth) and again.landmarks.shape == (len(truth), 478, 3)
    assert list(again.phones) == truth.timing.phones_at_frames(25, len(truth))
    # smile after speaking: neutral while the words last, smiling once they are over
    end = truth.timing.words[-1].end
    t = (np.arange(len(truth)) + 0.5) / 25
    assert set(truth.expression[t < end]) == {"neutral"}
    assert truth.expression[-1] == "smile" and truth.smile[-1] == pytest.approx(1.0)


def _middles(truth, labels):
    return truth.timing.middle_frames(labels, truth.fps, len(truth))


def test_mouth_follows_the_phones_in_truth_and_in_the_rendered_video(take):
    """Closed at every p/b/m middle and open at open vowels: in the rig's landmarks and as the
    project's landmark analysis (MediaPipe on the decoded video) measures it."""
    from talkinghead.vision.landmarks import CLOSED_GAP, EYE_OUTER, track_video

    folder, truth = take
    closed = _middles(truth, ("p", "b", "m"))
    opened = _middles(truth, OPEN_VOWELS)
    assert len(closed) >= 6 and len(opened) >= 3
    assert (truth.inner_gap[closed] == 0).all()
    assert (truth.inner_gap[opened] > 0.06 * truth.meta["mouth_width"]).all()
    track = track_video(folder / "t1.mp4")
    assert track.valid.all()
    p = track.points[..., :2]
    ratio = np.linalg.norm(p[:, 13] - p[:, 14], axis=1) / np.linalg.norm(
        p[:, EYE_OUTER[0]] - p[:, EYE_OUTER[1]], axis=1
    )
    assert (ratio[closed] < CLOSED_GAP).all(), ratio[closed]
    assert (ratio[opened] > 0.045).all(), ratio[opened]
    assert np.corrcoef(ratio, truth.inner_gap)[0, 1] > 0.9


def test_session_manifest_is_what_build_reads(tmp_path, face):
    from talkinghead.analysis.recordings import discover
    from talkinghead.studio.synthetic import Take, render_session

    takes = [Take("a", "Map it.", tail=0.2, lead=0.1), Take("b", "Pay me.", "smile", lead=0.1, tail=0.2)]
    manifest = render_session(takes, tmp_path / "s")
    rows = [json.loads(line) for line in manifest.read_text().splitlines()]
    assert [r["expression"] for r in rows] == ["neutral", "smile"]
    recs = discover([manifest])
    assert [r.id for r in recs] == ["a", "b"] and recs[1].expression == "smile" and recs[0].text == "Map it."
    assert all(r.video.is_file() for r in recs)
    # a folder that holds files is refused and left alone
    before = sorted(p.name for p in (tmp_path / "s").iterdir())
    with pytest.raises(InputError, match="already holds files"):
        render_session(takes, tmp_path / "s")
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == before


def test_bad_takes_are_refused():
    from talkinghead.studio.synthetic import Take, plan_session

    with pytest.raises(InputError):
        Take("x", "Hi.", expression="grin")
    with pytest.raises(InputError):
        Take("../x", "Hi.")
    with pytest.raises(InputError):
        plan_session([])
    takes = plan_session(["One.", "Two.", "Three."], smile=1, smile_after=2)
    kinds = [(t.expression, t.kind) for t in takes]
    assert kinds.count(("neutral", "speech")) == 3 and kinds.count(("smile", "speech")) == 1
    assert kinds.count(("smile_after", "speech")) == 2 and kinds[-1] == ("neutral", "conversation")


# --- through the real analysis --------------------------------------------------------------------


@pytest.mark.slow
def test_analysis_of_a_synthetic_session_recovers_its_truth(tmp_path):
    from talkinghead.analysis.build import build_speaker
    from talkinghead.database.store import open_speaker
    from talkinghead.studio import recovery
    from talkinghead.studio.synthetic import load_truth, plan_session, render_session

    sentences = ["Bob may pay me a big bag of apples.", "A happy puppy ran past the old barn."]
    manifest = render_session(plan_session(sentences, smile=1, smile_after=1), tmp_path / "session")
    report = build_speaker([manifest], tmp_path / "db", workers=2, progress=False)
    assert not report.skipped
    speaker = open_speaker(tmp_path / "db")
    truths = {p.stem: load_truth(p) for p in (tmp_path / "session").glob("*.mp4")}
    pose = recovery.pose_errors(speaker, truths)
    assert pose.rms < 2.0, pose.rms
    bounds = recovery.session_boundary_errors(speaker, truths)
    assert len(bounds) > 60 and bounds.mean() < 0.03
    smiling, neutral = recovery.smile_recall(speaker, truths)
    assert smiling > 0.95 and neutral > 0.9
    closed, opened = recovery.closures(speaker, truths)
    assert len(closed) >= 10 and (closed < 1.5).all(), closed
    assert (opened > 3.0).all(), opened


def test_run_middles_pick_the_middle_frame_of_each_run():
    from talkinghead.studio.recovery import run_middles

    frames = ["sil", "m", "ae", "p", "p", "iy", "b", "b", "b", "m"]
    assert run_middles(frames, ("p", "b", "m")).tolist() == [1, 4, 7, 9]
    assert run_middles([], ("p",)).tolist() == []


def test_a_switch_take_changes_expression_inside_its_words():
    """``smile_words`` spans make a smile rise and fall in the middle of a word's longest phone; the
    session's switch takes change every SWITCH_EVERY words, starting neutral and smiling in turn, and
    their manifest rows give each change at the frame the label changes."""
    from talkinghead.speech.timing import Segment, Timing
    from talkinghead.studio.synthetic import SWITCH_EVERY, Take, label_changes, plan_session, take_tracks

    t = np.arange(100) / 25.0
    rising = smile_track(t, "smile", 0.65, 4.0, spans=[(2.0, None)])
    assert rising[t < 1.85].max() == 0.0 and rising[t > 2.15].min() == pytest.approx(0.65)
    twice = smile_track(t, "smile", 0.65, 4.0, spans=[(None, 1.0), (3.0, None)])
    assert twice[0] == pytest.approx(0.65) and twice[(t > 1.15) & (t < 2.85)].max() == 0.0 and twice[-1] > 0.6
    words = tuple(Segment(w, 0.3 + 0.5 * i, 0.7 + 0.5 * i) for i, w in enumerate(["one", "two", "three", "four"]))
    phones = (Segment("sil", 0.0, 0.3), *(Segment(x, 0.3 + 0.5 * i + o, 0.3 + 0.5 * i + o + d)
              for i in range(4) for x, o, d in (("w", 0.0, 0.1), ("ah", 0.1, 0.2), ("n", 0.3, 0.1))))  # fmt: skip
    timing = Timing(2.6, words, phones)
    take = Take("x", "one two three four", "smile", smile_words=((2, None),))
    labels = take_tracks(take, timing, 25.0, np.random.default_rng(0))["expression"]
    first = int(np.argmax(labels == "smile"))
    assert set(labels[:first]) == {"neutral"} and set(labels[first:]) == {"smile"}
    assert 1.4 <= first / 25.0 <= 1.6  # inside the "ah" of "three" (1.4–1.6 s), at its middle
    assert label_changes(labels, 25.0) == [[first / 25.0, "smile"]]
    sentences = ["a b c d e f g h i j.", "k l m n o p q.", "r s."]
    takes = plan_session(sentences, smile=1, smile_after=0, switch=2)
    switches = [(x.name, x.smile_words) for x in takes if x.smile_words]
    assert SWITCH_EVERY == 3 and switches == [("s001_switch", ((3, 6),)), ("s002_switch", ((0, None),))]
    with pytest.raises(InputError, match="needs a smile take"):
        Take("y", "Hi there.", "neutral", smile_words=((1, None),))
    with pytest.raises(InputError, match="needs a smile take"):
        Take("y", "Hi there.", "smile", smile_words=((2, 1),))
    with pytest.raises(InputError, match="for 4 spoken words"):
        take_tracks(Take("z", "a b c d", "smile", smile_words=((4, None),)), timing, 25.0, np.random.default_rng(0))
