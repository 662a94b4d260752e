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


def _mask(spans: list[tuple[int, int]], n: int = 30) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    for a, b in spans:
        m[a:b] = True
    return m


def test_double_support_starts_a_low_landing_early_and_leaves_flights() -> None:
    """At 30 fps with 0.1 s (3 frames) of double support: a landing that overlaps the other foot's
    contact by one frame starts 3 frames before that contact ends, over frames where the foot is
    already low and slow (heel strike); a foot still high or swinging is not landed early; a 4-frame gap is a flight
    and stays; with ``double_support_s`` 0 nothing changes."""
    from wbr.contacts import with_double_support

    cfg = ContactConfig(double_support_s=0.1)
    right = _mask([(0, 15)])
    left = _mask([(14, 30)])
    low = np.ones(30, dtype=bool)
    left_out, right_out = with_double_support(left, right, low, low, 30.0, cfg)
    np.testing.assert_array_equal(left_out, _mask([(12, 30)]))
    np.testing.assert_array_equal(right_out, right)
    high = np.zeros(30, dtype=bool)
    high[13] = True  # low and slow only on the frame before the detected landing
    left_out, _ = with_double_support(left, right, high, low, 30.0, cfg)
    np.testing.assert_array_equal(left_out, _mask([(13, 30)]))
    flight = _mask([(19, 30)])
    left_out, right_out = with_double_support(flight, right, low, low, 30.0, cfg)
    np.testing.assert_array_equal(left_out, flight)
    off = with_double_support(left, right, low, low, 30.0, ContactConfig())
    np.testing.assert_array_equal(off[0], left)


def test_the_shipped_walk_gets_double_support_at_every_step() -> None:
    """On the shipped walk the detector alone gives at most one frame with both feet down at a
    step; with the centroidal mode's contacts every step has at least two."""
    from wbr.pipeline import CENTROIDAL_CONTACTS, canonical

    human = canonical(load_clip_npz(CLIPS / "walk.npz"))
    for cfg, least in ((None, 0), (CENTROIDAL_CONTACTS, 2)):
        c = detect_contacts(human, cfg).as_array()
        both = c.all(axis=1)
        steps = np.flatnonzero(np.diff(c[:, 0].astype(int)) == 1) + 1  # left landings
        runs = [int(both[s - 4 : s + 4].sum()) for s in steps if 4 <= s < len(c) - 4]
        assert runs and (min(runs) >= least if least else min(runs) <= 1), (cfg, runs)


def test_a_runs_rolling_stance_foot_is_in_contact_at_the_bodys_speed_ratio() -> None:
    """The shipped leap (CMU 49_04) starts with a run: its stance foot rolls heel to toe at up to a
    third of the body's speed, over the 0.35 m/s threshold, so at 30 fps the absolute thresholds
    end each stance a frame or two early. With ``stance_speed_ratio`` every stance is at least as
    long, some longer, the leap's own 14-frame flight stays, and the slow shipped clips keep
    their contacts to the frame."""
    from wbr.pipeline import CENTROIDAL_CONTACTS

    leap = load_clip_npz(CLIPS / "leap.npz")
    leap = dataclasses.replace(leap, positions=leap.positions[::4], fps=leap.fps / 4)
    relative = dataclasses.replace(CENTROIDAL_CONTACTS, stance_speed_ratio=0.35)
    before = detect_contacts(leap, CENTROIDAL_CONTACTS).as_array()
    after = detect_contacts(leap, relative).as_array()
    assert np.all(after[before])  # no contact frame lost
    assert after.sum() >= before.sum() + 3
    flight = "".join("f" if x else "." for x in ~after.any(axis=1))
    assert max(len(r) for r in flight.split(".")) >= 14  # the leap
    for name in ("walk", "gesture", "dance"):
        c = load_clip_npz(CLIPS / f"{name}.npz")
        np.testing.assert_array_equal(detect_contacts(c, relative).as_array(),
                                      detect_contacts(c, CENTROIDAL_CONTACTS).as_array())
