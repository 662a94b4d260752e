"""Pose-estimation-like corruption of a clean canonical clip: the input ``wbr eval --corrupt`` feeds the priors.

A video pose estimator's output differs from motion capture in four ways, each one field of
:class:`CorruptionConfig` (seeded, so a protocol is reproducible):

- **left/right swaps**: for a few frames the estimator confuses the two arms; the left arm's
  joints (shoulder, elbow, wrist) take the right arm's positions and the other way round.
- **jitter**: every joint sample gets isotropic Gaussian noise of standard deviation ``jitter_m``
  per axis (metres).
- **missing joint-frames**: a fraction of the (frame, joint) samples, drawn uniformly without
  replacement, is not observed.
- **occlusion**: one arm's joints are not observed for a run of consecutive frames.

They are applied in that order: the estimator confuses the limbs, each estimate is noisy, and a
sample it loses is **held at its last estimate** (noise included), as estimators and trackers do.
The hold is in the estimator's coordinates: a 3D video estimator reports the pelvis trajectory and
a root-relative pose, so a hidden pelvis keeps its last world position and a hidden joint keeps its
last offset from the pelvis (added to the pelvis of its own frame). A sample hidden before the
joint's first observed frame takes that first observation. No NaN reaches a prior: the filled
clip is the one input every prior (``ik-only``, ``rotation-copy``, ``learned``) and the contact
detector read.

The clip carries joint positions only; ``rotation-copy`` and ``learned`` derive their bone
directions (the rotations) from those positions, so they see the same corruption the positions
carry (a swapped arm is a swapped bone direction, a jittered joint a jittered direction).

Random draws come from one ``numpy.random.Generator`` per corruption kind, spawned from
``SeedSequence(seed)``: a clip's corruption depends only on the clip and the config, and two
configs that share a kind and its values (``jitter-2.5cm`` and ``pose-estimator``) draw the same
values for it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, canonical_positions
from wbr.types import HumanClip

#: The arms, by side.
ARMS: tuple[str, ...] = ("left", "right")
#: Canonical indices of each arm's joints (shoulder, elbow, wrist): what a swap exchanges and an
#: occlusion hides.
ARM_JOINTS: dict[str, tuple[int, ...]] = {
    side: tuple(JOINT_INDEX[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist")) for side in ARMS
}
#: The preset name of the uncorrupted input (the clean row of ``wbr eval --corrupt``).
CLEAN = "clean"

_PELVIS = JOINT_INDEX["pelvis"]
_STREAMS = ("swap", "jitter", "missing", "occlusion")


@dataclass(frozen=True)
class CorruptionConfig:
    """What :func:`corrupt_clip` does to a clip (all off by default: the clean clip).

    Attributes:
        seed: seed of the random draws (>= 0).
        jitter_m: standard deviation of the Gaussian noise on each coordinate of each joint
            sample (metres, >= 0).
        missing_fraction: fraction of the (frame, joint) samples hidden, in [0, 1); the count
            is ``round(missing_fraction * T * J)``.
        swap_count: number of left/right arm swaps (>= 0), placed one in each of ``swap_count``
            equal parts of the clip, so they never overlap.
        swap_frames: length of each swap (frames, >= 1 when ``swap_count`` > 0).
        occlusion_arm: the arm an occlusion hides, "left" or "right".
        occlusion_frames: length of the one occlusion (frames, >= 0; 0: none).
    """

    seed: int = 0
    jitter_m: float = 0.0
    missing_fraction: float = 0.0
    swap_count: int = 0
    swap_frames: int = 0
    occlusion_arm: str = "left"
    occlusion_frames: int = 0

    def __post_init__(self) -> None:
        def fail(field: str, expected: str) -> None:
            raise ValueError(f"CorruptionConfig.{field}: expected {expected}, found {getattr(self, field)!r}")

        for name in ("seed", "swap_count", "swap_frames", "occlusion_frames"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                fail(name, "an integer >= 0")
        if not (isinstance(self.jitter_m, (int, float)) and math.isfinite(self.jitter_m) and self.jitter_m >= 0):
            fail("jitter_m", "a finite number of metres >= 0")
        if not (isinstance(self.missing_fraction, (int, float)) and 0.0 <= self.missing_fraction < 1.0):
            fail("missing_fraction", "a fraction in [0, 1)")
        if self.swap_count > 0 and self.swap_frames < 1:
            fail("swap_frames", "at least 1 frame when swap_count > 0")
        if self.occlusion_arm not in ARMS:
            fail("occlusion_arm", f"one of {', '.join(ARMS)}")

    @property
    def is_clean(self) -> bool:
        """True when the config changes nothing."""
        return (self.jitter_m == 0 and self.missing_fraction == 0 and self.swap_count == 0
                and self.occlusion_frames == 0)

    def describe(self) -> str:
        """One line naming what is corrupted, e.g. "jitter 2.5 cm, 5% missing, 1 swap of 5 frames"."""
        parts = []
        if self.jitter_m:
            parts.append(f"jitter {self.jitter_m * 100:g} cm")
        if self.missing_fraction:
            parts.append(f"{self.missing_fraction * 100:g}% of joint-frames missing")
        if self.swap_count:
            parts.append(f"{self.swap_count} left/right arm swap(s) of {self.swap_frames} frames")
        if self.occlusion_frames:
            parts.append(f"{self.occlusion_arm} arm occluded for {self.occlusion_frames} frames")
        return ", ".join(parts) or "none"


#: The named protocols of ``wbr eval --corrupt`` (seed 0; ``--corrupt-seed`` replaces it).
#: ``pose-estimator`` combines jitter, missing samples and a swap, the issue's measurement.
PRESETS: dict[str, CorruptionConfig] = {
    "jitter-1cm": CorruptionConfig(jitter_m=0.01),
    "jitter-2.5cm": CorruptionConfig(jitter_m=0.025),
    "missing-5%": CorruptionConfig(missing_fraction=0.05),
    "swap": CorruptionConfig(swap_count=1, swap_frames=5),
    "occlude-arm": CorruptionConfig(occlusion_arm="left", occlusion_frames=10),
    "pose-estimator": CorruptionConfig(jitter_m=0.025, missing_fraction=0.05, swap_count=1, swap_frames=5),
}
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def get_preset(name: str, seed: int = 0) -> CorruptionConfig:
    """The preset called ``name`` (one of ``PRESET_NAMES``) with its seed set to ``seed``.

    Raises:
        ValueError: unknown name (the message lists the presets) or a bad seed.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown corruption preset {name!r}; expected one of {', '.join(PRESET_NAMES)}")
    return dataclasses.replace(PRESETS[name], seed=seed)


@dataclass(frozen=True)
class CorruptedClip:
    """A corrupted clip and where it was corrupted.

    Attributes:
        clip: the corrupted canonical clip, hidden samples filled (what the priors read); same
            T, fps and joints as the clean clip.
        swapped: (T,) bool, frames whose arms were swapped.
        missing: (T, 18) bool, samples hidden by ``missing_fraction``.
        occluded: (T, 18) bool, samples hidden by the occlusion.
        config: the config that made it.
    """

    clip: HumanClip
    swapped: NDArray[np.bool_]
    missing: NDArray[np.bool_]
    occluded: NDArray[np.bool_]
    config: CorruptionConfig

    @property
    def hidden(self) -> NDArray[np.bool_]:
        """(T, 18) bool, samples held at their last estimate (missing or occluded)."""
        return self.missing | self.occluded


def corrupt_clip(clip: HumanClip, config: CorruptionConfig, where: str = "clip") -> CorruptedClip:
    """Corrupt a clean clip as a video pose estimator would (see the module docstring).

    Args:
        clip: the clean clip on the canonical skeleton (any joint order; extra joints dropped).
        config: what to corrupt, and the seed.
        where: what to name in errors (a file).

    Returns:
        The corrupted clip (canonical order) and the masks of what was changed.

    Raises:
        ValueError: the clip is too short for the swaps or the occlusion (names the field).
        UnknownJointError: the clip is not on the canonical skeleton.
    """
    clean = canonical_positions(clip, where)
    held, swapped, missing, occluded = corrupt_positions(clean, config, where)
    note = f"corrupted ({config.describe()}, seed {config.seed})"
    out = dataclasses.replace(
        clip, positions=held, joint_names=CANONICAL_JOINTS, parents=np.asarray(CANONICAL_PARENTS, dtype=np.int64),
        skeleton="canonical", source=f"{clip.source}; {note}" if clip.source else note,
    )
    return CorruptedClip(out, swapped, missing, occluded, config)


def corrupt_positions(
    clean: NDArray[np.float64], config: CorruptionConfig, where: str = "clip"
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
    """The corruption of :func:`corrupt_clip` on canonical positions (training augmentation uses it too).

    Args:
        clean: (T, 18, 3) canonical positions (metres), pelvis first.
        config: what to corrupt, and the seed.
        where: what to name in errors.

    Returns:
        The corrupted positions (T, 18, 3), hidden samples held; the (T,) swapped frames; the
        (T, 18) missing and occluded samples.
    """
    t, j = clean.shape[:2]
    rng = dict(zip(_STREAMS, (np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(4))))
    obs = clean.copy()
    swapped = swap_frames(t, config.swap_count, config.swap_frames, rng["swap"], where)
    left, right = ARM_JOINTS["left"], ARM_JOINTS["right"]
    rows = np.flatnonzero(swapped)
    obs[np.ix_(rows, np.array(left + right))] = clean[np.ix_(rows, np.array(right + left))]
    if config.jitter_m > 0:
        obs += rng["jitter"].normal(0.0, config.jitter_m, size=obs.shape)
    missing = np.zeros((t, j), dtype=bool)
    n_missing = round(config.missing_fraction * t * j)
    missing.flat[rng["missing"].choice(t * j, size=n_missing, replace=False)] = True
    occluded = np.zeros((t, j), dtype=bool)
    if config.occlusion_frames:
        if config.occlusion_frames > t:
            raise ValueError(f"{where}: CorruptionConfig.occlusion_frames = {config.occlusion_frames} is longer "
                             f"than the clip ({t} frames)")
        start = int(rng["occlusion"].integers(0, t - config.occlusion_frames + 1))
        occluded[start:start + config.occlusion_frames, list(ARM_JOINTS[config.occlusion_arm])] = True
    return hold_hidden(obs, missing | occluded, where), swapped, missing, occluded


def swap_frames(t: int, count: int, frames: int, rng: np.random.Generator, where: str = "clip") -> NDArray[np.bool_]:
    """(t,) bool: ``count`` runs of ``frames`` frames, one at a uniform start inside each of
    ``count`` equal parts of the clip (so they never overlap).

    Raises:
        ValueError: the parts are shorter than ``frames``.
    """
    out = np.zeros(t, dtype=bool)
    if count == 0:
        return out
    part = t // count
    if part < frames:
        raise ValueError(f"{where}: CorruptionConfig.swap_count = {count} swaps of swap_frames = {frames} frames "
                         f"do not fit one per part of a {t}-frame clip (needs {count * frames} frames)")
    for i in range(count):
        start = i * part + int(rng.integers(0, part - frames + 1))
        out[start:start + frames] = True
    return out


def hold_hidden(obs: NDArray[np.float64], hidden: NDArray[np.bool_], where: str = "clip") -> NDArray[np.float64]:
    """Hidden samples held at their last observed value, in the estimator's coordinates.

    The pelvis is held in the world frame; every other joint at its last observed offset from the
    pelvis (both observed on that same frame), added to the (possibly held) pelvis of its frame.
    A sample before the joint's first observation takes the first observation.

    Args:
        obs: (T, 18, 3) observed positions (metres), pelvis first.
        hidden: (T, 18) bool, samples not observed.
        where: what to name in errors.

    Returns:
        (T, 18, 3) positions with every hidden sample filled.

    Raises:
        ValueError: a joint is hidden on every frame.
    """
    t = obs.shape[0]
    never = np.flatnonzero(hidden.all(axis=0))
    if never.size:
        raise ValueError(f"{where}: joint '{CANONICAL_JOINTS[int(never[0])]}' is hidden on every frame "
                         f"(lower CorruptionConfig.missing_fraction or use a longer clip)")
    frame = np.where(hidden, -1, np.arange(t)[:, None])
    source = np.maximum.accumulate(frame, axis=0)
    first = np.argmax(~hidden, axis=0)
    source = np.where(source < 0, first[None, :], source)
    cols = np.arange(obs.shape[1])[None, :]
    root = obs[source[:, _PELVIS], _PELVIS]
    rel = obs - obs[:, [_PELVIS]]
    filled = rel[source, cols] + root[:, None, :]
    filled[:, _PELVIS] = root
    # Only samples that are hidden or sit on a hidden pelvis move (observed ones stay bit-exact).
    moved = hidden | hidden[:, [_PELVIS]]
    out = obs.copy()
    out[moved] = filled[moved]
    return out
