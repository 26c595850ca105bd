"""The change of speed of Hermite joins, estimated for all pairs at once (synthesis.join_speed)."""

from __future__ import annotations

import numpy as np

from talkinghead.synthesis.backdrop import Still, jerk, join_alpha
from talkinghead.synthesis.join_speed import join_speed_change, recorded_speed_change

FPS = 25.0


def _still(pose: np.ndarray, speed: np.ndarray, came: np.ndarray) -> Still:
    return Still("u", 0, pose, speed, np.zeros(6), pose, came)


def test_the_estimate_is_the_join_the_backdrop_lays_out():
    rng = np.random.default_rng(3)
    pa, pb = rng.normal(0, 3, (12, 6)), rng.normal(0, 3, (12, 6))
    va, vb, came = rng.normal(0, 2, (12, 6)), rng.normal(0, 2, (12, 6)), rng.normal(0, 2, (12, 6))
    compared = 0
    for frames in (4, 12):
        est = join_speed_change(pa, came, va, pb, vb, FPS, frames)
        assert est.shape == (12, 2)
        for m in range(12):
            a, b = _still(pa[m], va[m], came[m]), _still(pb[m], vb[m], vb[m])
            alpha = join_alpha(a, b, frames, FPS, "hermite")
            if alpha.min() > -0.25 and alpha.max() < 1.25:  # within the overshoot the backdrop clips to
                np.testing.assert_allclose(est[m], jerk(a, b, alpha, FPS), rtol=1e-9, atol=1e-9)  # as laid out
                compared += 1
    assert compared >= 12


def test_a_longer_join_changes_the_speed_less():
    pa, pb, zero = np.zeros((1, 6)), np.array([[4.0, 0, 0, 2.0, 0, 0]]), np.zeros((1, 6))
    short, long = (join_speed_change(pa, zero, zero, pb, zero, FPS, n)[0] for n in (3, 12))
    assert (long < short).all() and (long > 0).all()


def test_recorded_changes_of_speed():
    steady = np.tile([1.0, 0, 0, 0, 0, 0], (20, 1))
    jolt = np.vstack([np.zeros((10, 6)), np.tile([0, 0, 0, 3.0, 4.0, 0], (10, 1))])
    p95 = recorded_speed_change([steady, jolt], 100.0)
    np.testing.assert_allclose(p95, [0.0, 5.0])
    assert np.isinf(recorded_speed_change([np.zeros((1, 6))])).all()
