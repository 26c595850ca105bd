"""``report-expressions`` (app.expressions, evaluate.expressions): neutral against smiling mouths of the
built-in default speaker (thesis sec. 3.2, Fig. 3.4–3.8, Eq. 3.1–3.2), and its refusals."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from conftest import assert_bad_output_folders_refused, assert_pngs
from talkinghead.app import expressions as app_expressions
from talkinghead.app.expressions import FILES, report_expressions
from talkinghead.cli import main
from talkinghead.errors import InputError
from talkinghead.evaluate.expressions import expression_report
from talkinghead.models.switching import switching_matrix
from talkinghead.studio.default import open_default_speaker


@pytest.fixture(scope="module")
def speaker():
    return open_default_speaker(progress=False)


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("expressions") / "report"
    assert main(["report-expressions", "-o", str(folder)]) == 0
    return folder, json.loads((folder / "expressions.json").read_text())


def test_the_folder_holds_the_plots_and_their_numbers(reported):
    folder, numbers = reported
    assert sorted(p.name for p in folder.iterdir()) == sorted(FILES)
    assert_pngs(folder, FILES[:3])
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".")]  # no partial folder left
    assert numbers["threshold"] > 0 and numbers["threshold_source"] == "the database's switching matrix"
    assert len(numbers["pca_scatter_visemes"]) >= 1


def test_the_numbers_are_those_of_the_frames(reported, speaker):
    """Means, deviations and counts recomputed from the valid frames of one viseme; the stored switching
    matrix is the one Eq. 3.1–3.2 gives at its threshold; shares are shares."""
    _, numbers = reported
    f = speaker.frames
    for e in ("neutral", "smile"):
        m = f.valid & (f.expression == e) & (f.viseme == 1)
        g = numbers["geometry"][e]
        assert g["frames"][0] == m.sum() > 0
        assert g["width_mean"][0] == pytest.approx(f.mouth_width[m].mean(), abs=1e-3)
        assert g["width_std"][0] == pytest.approx(f.mouth_width[m].std(), abs=1e-3)
        assert g["height_mean"][0] == pytest.approx(f.outer_height[m].mean(), abs=1e-3)
        assert numbers["overall"][e]["frames"] == (f.valid & (f.expression == e)).sum()
    stored = speaker.switching()
    assert np.allclose(numbers["switching"]["neutral_to_smile"], stored.forward, atol=1e-4)
    again = switching_matrix(f.pca, f.viseme, f.expression, threshold=stored.threshold, valid=f.valid,
                             n_pca=stored.n_pca)  # fmt: skip
    assert np.allclose(again.forward, stored.forward) and np.allclose(again.backward, stored.backward)
    for name, counts, p in (("neutral_to_smile", stored.source_counts, stored.forward),
                            ("smile_to_neutral", stored.target_counts, stored.backward)):  # fmt: skip
        s = numbers["switchable"][name]
        assert 0 <= s["share_same_viseme"] <= s["share"] <= 1
        assert s["switchable"] + s["non_switchable_width"]["frames"] == s["images"] == counts.sum()
        # an image switchable to its own viseme is what the matrix's diagonal counts
        assert s["share_same_viseme"] == pytest.approx((np.diag(p) * counts).sum() / counts.sum(), abs=1e-4)
        # an image switchable to any viseme: at least the share of its best target viseme
        share = np.array([np.nan if x is None else x for x in s["per_viseme"]["share"]])
        assert np.all(share[counts > 0] >= p.max(axis=1)[counts > 0] - 1e-4)


def test_a_given_threshold_recomputes_the_matrix(tmp_path, speaker):
    small = report_expressions(tmp_path / "small", threshold=0.5).numbers
    large = report_expressions(tmp_path / "large", threshold=2.0).numbers
    assert small["threshold"] == 0.5 and small["threshold_source"] == "given (--threshold)"
    for name in ("neutral_to_smile", "smile_to_neutral"):
        assert small["switchable"][name]["share"] <= large["switchable"][name]["share"]
    with pytest.raises(SystemExit) as refused:
        main(["report-expressions", "-o", str(tmp_path / "bad"), "--threshold", "-1"])
    assert refused.value.code == 2 and not (tmp_path / "bad").exists()
    with pytest.raises(InputError, match="--threshold"):
        report_expressions(tmp_path / "bad", threshold=float("nan"))


def test_one_expression_only_is_refused_naming_the_missing_one(speaker, tmp_path, capsys, monkeypatch):
    """A database of neutral frames only (the default speaker's frames relabelled)."""
    neutral = dataclasses.replace(speaker.frames, expression=np.full(len(speaker.frames), "neutral"))
    with pytest.raises(InputError, match="no valid smile frames"):
        expression_report(neutral, None)
    alone = dataclasses.replace(speaker, frames=neutral)
    monkeypatch.setattr(app_expressions, "open_default_speaker", lambda **_: alone)
    assert main(["report-expressions", "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "no valid smile frames" in err and "neutral" in err and not (tmp_path / "out").exists()


def test_a_bad_output_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(
        app_expressions, "open_default_speaker", lambda **_: pytest.fail("opened the speaker")
    )
    assert_bad_output_folders_refused(tmp_path, capsys, monkeypatch, ["report-expressions"])
