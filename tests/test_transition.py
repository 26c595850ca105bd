"""Optical-flow transitions between head-motion patterns (synthesis.transition, thesis Eq. 4.15–4.39)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import data_path
from talkinghead.errors import InputError
from talkinghead.synthesis.transition import (
    FLOWS,
    alpha_schedule,
    local_consistency_error,
    morph_frames,
    optical_flow,
    psnr,
    warped_onto,
)


def _texture(shift: float = 0.0, size: int = 96) -> np.ndarray:
    """A smooth RGB texture, moved right by ``shift`` pixels."""
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    x = xs - shift
    g = 128 + 50 * np.sin(x / 5.0) * np.cos(ys / 7.0) + 30 * np.sin((x + ys) / 11.0)
    return np.repeat(np.clip(g, 0, 255)[..., None], 3, axis=2).astype(np.uint8)


def test_alpha_schedules_of_eq_4_26_4_27_and_hermite():
    lin = alpha_schedule(4, "linear")
    assert np.allclose(lin, [0.2, 0.4, 0.6, 0.8])  # Eq. 4.26
    sine = alpha_schedule(4, "sine")
    assert np.all(np.diff(sine) > 0) and np.allclose(sine + sine[::-1], 1.0)  # Eq. 4.27, symmetric
    assert np.allclose(alpha_schedule(4, y0=0.0, y1=2.0, t0=2.0, t1=2.0), lin)  # constant speed: linear
    eased = alpha_schedule(4, y0=0.0, y1=2.0, t0=0.0, t1=0.0)  # at rest at both ends: slow, fast, slow
    x = np.arange(1, 5) / 5
    assert np.allclose(eased, 3 * x**2 - 2 * x**3)
    assert alpha_schedule(0).size == 0
    with pytest.raises(InputError):
        alpha_schedule(3, "cubic")


def test_a_morph_moves_the_frame_along_its_flow():
    a, b = _texture(0.0), _texture(4.0)
    forward, backward = optical_flow(a, b), optical_flow(b, a)
    inner = (slice(12, -12), slice(12, -12))
    assert np.median(forward[inner][..., 0]) == pytest.approx(4.0, abs=0.3)
    assert np.mean(local_consistency_error(forward, backward)[inner]) < 0.5  # Eq. 4.22
    assert psnr(warped_onto(a, b, forward)[inner], a[inner]) > 30  # Eq. 4.25
    half = morph_frames(a, b, 0.5, forward, backward)  # Eq. 4.21
    assert psnr(half[inner], _texture(2.0)[inner]) > 30
    assert psnr(half[inner], a[inner]) < psnr(half[inner], _texture(2.0)[inner])
    with pytest.raises(InputError):
        morph_frames(a, b, 1.6, forward, backward)
    with pytest.raises(InputError, match="fine, fast"):
        optical_flow(a, b, "coarse")
    with pytest.raises(InputError, match="fine, fast"):
        morph_frames(a, b, 0.5, forward, backward, "coarse")


def test_a_fast_morph_cross_dissolves_plainly_and_lands_as_the_fine_one():
    """``fast`` blends the two warped frames plainly; ``fine`` keeps their texture (it differs from the
    plain blend where the two do not line up), and both land halfway."""
    a, b = _texture(0.0), _texture(4.0)
    forward, backward = optical_flow(a, b, "fast"), optical_flow(b, a, "fast")
    inner = (slice(12, -12), slice(12, -12))
    fast, fine = (morph_frames(a, b, 0.5, forward, backward, d) for d in ("fast", "fine"))
    for half in (fast, fine):
        assert psnr(half[inner], _texture(2.0)[inner]) > 30
    noisy = np.random.default_rng(0).integers(0, 255, a.shape, np.uint8)
    zero = np.zeros((*a.shape[:2], 2), np.float32)
    plain = morph_frames(a, noisy, 0.5, zero, zero, "fast")
    assert np.abs(plain.astype(int) - (a.astype(int) + noisy) / 2).max() <= 1
    assert np.abs(morph_frames(a, noisy, 0.5, zero, zero, "fine").astype(int) - plain).mean() > 1


@pytest.mark.parametrize("detail", list(FLOWS))
def test_a_recorded_head_turn_is_followed_by_the_flow(detail):
    from talkinghead.vision.video import read_frames

    video = data_path("vidtimit_fadg0", "head2.mp4")
    frames = [f for k, f in zip(range(60), read_frames(video), strict=False) if k in (40, 43)]
    a, b = frames
    forward, backward = optical_flow(a, b, detail), optical_flow(b, a, detail)
    h, w = a.shape[:2]
    face = (slice(h // 4, 3 * h // 4), slice(w // 4, 3 * w // 4))
    assert np.isfinite(local_consistency_error(forward, backward)[face]).all()
    assert psnr(warped_onto(a, b, forward)[face], a[face]) > psnr(b[face], a[face])  # the flow explains the motion
