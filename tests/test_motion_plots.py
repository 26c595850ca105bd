"""``plot-motion`` (app.motion, evaluate.motion_plots): a text's head motion as planned, plotted like
Fig. 4.10 and 4.13–4.16, on the built-in default speaker, and its refusals of a bad output folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import assert_bad_output_folders_refused, assert_pngs
from talkinghead.app.motion import FILES, plot_motion
from talkinghead.studio.default import open_default_speaker
from talkinghead.synthesis.headmotion import camera_distance
from talkinghead.vision.motion import pose_units

TEXT = ('Hello there, I am the default speaker. <prosody motion="medium">I am listening to you now.</prosody> '
        "<head_motion_break/> And now I speak again, with my head moving as it likes.")  # fmt: skip


@pytest.fixture(scope="module")
def plotted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("motion") / "plots"
    return plot_motion(TEXT, folder), folder


def test_the_folder_holds_the_plots_and_their_numbers(plotted):
    result, folder = plotted
    assert sorted(p.name for p in folder.iterdir()) == sorted(FILES)
    assert_pngs(folder, FILES[:2])
    numbers = json.loads((folder / "motion.json").read_text())
    assert numbers["frames"] == result.series.frames > 0
    assert set(numbers["speed"]) == {"cut", "linear", "sine", "hermite"}
    assert numbers["dominant_rotation"] in ("rx", "ry", "rz")
    assert len(numbers["joins"]) >= 1 and all(len(v) == numbers["frames"] for v in numbers["speed"].values())


def test_the_plotted_poses_are_those_say_plans(plotted):
    """The numbers are the poses of the plans the synthesizer made of the text (Hermite α), and laying
    their windows out again with Hermite α changes nothing."""
    result, folder = plotted
    numbers = json.loads((folder / "motion.json").read_text())
    speaker = open_default_speaker(progress=False)
    distance = camera_distance(speaker.background_rows())
    own = pose_units(np.vstack([b.poses for b in result.backdrops]), distance)
    names = ("rx", "ry", "rz", "tx", "ty", "tz")
    for layout in (numbers["planned"], numbers["poses"]["hermite"]):
        plotted_poses = np.column_stack([layout[k] for k in names])
        assert plotted_poses.shape == own.shape
        assert np.abs(plotted_poses - own).max() < 1e-3
    joins = [j for b in result.backdrops for j in b.joins if j is not None]
    assert [len(j["alpha"]) for j in numbers["joins"]] == [j.frames for j in joins]
    assert all(np.allclose(a["alpha"], j.alpha) for a, j in zip(numbers["joins"], joins, strict=True))


def test_hermite_alpha_keeps_other_speeds_at_the_joins_than_linear(plotted):
    """Fig. 4.13–4.14: over the same windows the joins' speeds differ by schedule; linear α moves
    the pose in equal steps through a morph, and the cut jumps where the morph glides."""
    _, folder = plotted
    numbers = json.loads((folder / "motion.json").read_text())
    peaks = numbers["speed_at_joins"]
    assert len(peaks["hermite"]) == len(numbers["joins"])
    assert max(abs(h - li) for h, li in zip(peaks["hermite"], peaks["linear"], strict=True)) > 1e-2
    d = numbers["dominant_rotation"]
    linear, cut = np.asarray(numbers["poses"]["linear"][d]), np.asarray(numbers["poses"]["cut"][d])
    for j in numbers["joins"]:
        a, n = j["at"], j["frames"]
        if a == 0 or n < 1:
            continue
        steps = np.diff(linear[a - 1 : a + n + 1])  # from the frame before through the morph to b
        assert np.allclose(steps, steps[0], atol=2e-3), (j["at"], steps)
        assert not np.allclose(linear[a : a + n], cut[a : a + n], atol=1e-3)  # the morph is not the cut


def test_a_bad_output_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    assert_bad_output_folders_refused(tmp_path, capsys, monkeypatch, ["plot-motion", "Hello."])
