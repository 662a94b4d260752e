"""Foot-contact detection on the shipped clips, clean and with pose-estimation-like jitter."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wbr.contacts import ContactConfig, detect_contacts, jitter_m
from wbr.io.clip_npz import load_clip_npz
from wbr.skeleton import LEFT_FOOT

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def _f1(got: np.ndarray, ref: np.ndarray) -> float:
    return float(2 * (got & ref).sum() / max(1, got.sum() + ref.sum()))


def _noisy(clip, sigma_m: float, seed: int = 0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    return dataclasses.replace(clip, positions=clip.positions + rng.normal(scale=sigma_m, size=clip.positions.shape))


def test_jitter_estimate_of_white_noise() -> None:
    walk = load_clip_npz(CLIPS / "walk.npz")
    z = walk.positions[:, LEFT_FOOT[0], 2]
    assert jitter_m(z) < 0.003  # recorded mocap: the foot's own motion reads as little jitter
    for sigma in (0.01, 0.025):
        est = jitter_m(_noisy(walk, sigma).positions[:, LEFT_FOOT[0], 2])
        assert est == pytest.approx(sigma, rel=0.25)


@pytest.mark.parametrize(("clip", "sigma_m"), [("walk", 0.025), ("dance", 0.025), ("leap", 0.01)])
def test_contacts_survive_jitter(clip: str, sigma_m: float) -> None:
    """2.5 cm of white noise at 30 fps reads as 0.7 m/s and lifts the floor estimate by 6 cm: the
    unfiltered detector found no contact at all on the walk (the robot then floated through the
    clip). Filtered, the contacts agree with the clean clip's."""
    c = load_clip_npz(CLIPS / f"{clip}.npz")
    ref = detect_contacts(c).as_array()
    noisy = _noisy(c, sigma_m)
    got = detect_contacts(noisy).as_array()
    assert _f1(got, ref) >= 0.85
    unfiltered = detect_contacts(noisy, ContactConfig(noise_m_s=np.inf)).as_array()
    assert _f1(unfiltered, ref) < _f1(got, ref)


@pytest.mark.parametrize("clip", ["walk", "gesture", "dance", "leap"])
def test_clean_clips_are_not_filtered(clip: str) -> None:
    c = load_clip_npz(CLIPS / f"{clip}.npz")
    assert np.array_equal(detect_contacts(c).as_array(), detect_contacts(c, ContactConfig(noise_m_s=np.inf)).as_array())
