"""Skeleton presets: which source joint each canonical joint (wbr/skeleton.py) is, per skeleton family.

Conventions shared by every preset:

- ``shoulder`` is the glenohumeral joint (LeftArm, lShldr, UpperArm_L, 3dsMax LeftShoulder), never
  the clavicle (MotionBuilder LeftShoulder, LeftCollar, lCollar, Shoulder_L).
- ``neck`` is the base of the neck, at about shoulder height.
- ``spine`` (chest) is the spine joint at chest height below the neck base, the one the clavicles
  branch from where that joint is distinct from the neck base (DAZ ``chest``, Bandai ``Chest``,
  LAFAN1/Mixamo ``Spine2``, SMPL ``spine3``). In the CMU MotionBuilder and 3dsMax skeletons the
  clavicles and the neck start together at ``Spine1``/``Chest2`` (zero offsets), which is the neck
  base, so ``spine`` there is the joint below (``Spine`` / ``Chest``, ~12 cm lower) and the
  spine-neck bone keeps a length.
- ``toe`` is the ball of the foot (ToeBase / Toes / LeftToe); the DAZ figure has no toe joint and
  its foot End Site (``lFoot_end``, 13 cm ahead of the ankle) stands in.

Names are matched case-insensitively after stripping namespace prefixes (``mixamorig:Hips`` ->
``hips``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from wbr.errors import UnknownJointError
from wbr.skeleton import CANONICAL_JOINTS


@dataclass(frozen=True)
class SkeletonPreset:
    """A name map from one skeleton family to the canonical joints.

    Attributes:
        name: preset name (``--skeleton`` value).
        description: where this skeleton comes from.
        joints: one source joint name per canonical joint, in ``CANONICAL_JOINTS`` order.
        signature: extra names typical of this family, used only to rank presets that all match.
        licence: licence / acknowledgement text for clips known to use this skeleton ("" if unknown).
    """

    name: str
    description: str
    joints: tuple[str, ...]
    signature: tuple[str, ...] = ()
    licence: str = ""

    def mapping(self) -> dict[str, str]:
        """Canonical joint name -> source joint name."""
        return dict(zip(CANONICAL_JOINTS, self.joints, strict=True))


def normalise_name(name: str) -> str:
    """Lower-case a joint name and strip a namespace prefix (``mixamorig:LeftArm`` -> ``leftarm``)."""
    for sep in (":", "|"):
        name = name.rsplit(sep, 1)[-1]
    return name.strip().lower()


CMU_ACKNOWLEDGEMENT = (
    "CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu); free for research, may be included "
    "in products but not resold. The data used in this project was obtained from mocap.cs.cmu.edu. "
    "The database was created with funding from NSF EIA-0196217. BVH conversions by Bruce Hahne "
    "(cgspeed.com)."
)
BANDAI_LICENCE = (
    "Bandai-Namco-Research-Motiondataset-1, (c) 2022 Bandai Namco Research Inc., CC BY-NC 4.0 "
    "(non-commercial); Kobayashi et al., arXiv:2306.08861 (2023)."
)


def _lr(
    pelvis: str,
    leg: tuple[str, str, str, str],
    trunk: tuple[str, str, str],
    arm: tuple[str, str, str],
    left: str,
    right: str,
) -> tuple[str, ...]:
    """Build the 18 names from left-side templates; ``{s}`` is replaced by the side token."""

    def side(names: tuple[str, ...], s: str) -> tuple[str, ...]:
        return tuple(n.format(s=s) for n in names)

    return (pelvis, *side(leg, left), *side(leg, right), *trunk, *side(arm, left), *side(arm, right))


PRESETS: tuple[SkeletonPreset, ...] = (
    SkeletonPreset(
        "canonical",
        "wbr canonical skeleton (18 joints)",
        CANONICAL_JOINTS,
    ),
    SkeletonPreset(
        "cmu-mb",
        "CMU mocap, cgspeed MotionBuilder-friendly BVH (31 joints)",
        _lr(
            "Hips",
            ("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase"),
            ("Spine", "Neck", "Head"),
            ("{s}Arm", "{s}ForeArm", "{s}Hand"),
            "Left",
            "Right",
        ),
        signature=("LHipJoint", "RHipJoint", "LowerBack", "Spine1", "Neck1"),
        licence=CMU_ACKNOWLEDGEMENT,
    ),
    SkeletonPreset(
        "cmu-3dsmax",
        "CMU mocap, cgspeed 3dsMax-friendly BVH (131_02: LeftHip, Chest, lowerneck ...)",
        _lr(
            "Hips",
            ("{s}Hip", "{s}Knee", "{s}Ankle", "{s}Toe"),
            ("Chest", "lowerneck", "Head"),
            ("{s}Shoulder", "{s}Elbow", "{s}Wrist"),
            "Left",
            "Right",
        ),
        signature=("LeftCollar", "RightCollar", "Chest2", "lowerback"),
        licence=CMU_ACKNOWLEDGEMENT,
    ),
    SkeletonPreset(
        "cmu-daz",
        "CMU mocap, cgspeed DAZ-friendly BVH (hip, lThigh, lShin, lFoot, abdomen, chest ...)",
        _lr(
            "hip",
            ("{s}Thigh", "{s}Shin", "{s}Foot", "{s}Foot_end"),
            ("chest", "neck", "head"),
            ("{s}Shldr", "{s}ForeArm", "{s}Hand"),
            "l",
            "r",
        ),
        signature=("abdomen", "lCollar", "rCollar", "lButtock", "rButtock"),
        licence=CMU_ACKNOWLEDGEMENT,
    ),
    SkeletonPreset(
        "bandai",
        "Bandai Namco Research Motiondataset (joint_Root, UpperLeg_L, LowerArm_R ...)",
        _lr(
            "Hips",
            ("UpperLeg_{s}", "LowerLeg_{s}", "Foot_{s}", "Toes_{s}"),
            ("Chest", "Neck", "Head"),
            ("UpperArm_{s}", "LowerArm_{s}", "Hand_{s}"),
            "L",
            "R",
        ),
        signature=("joint_Root", "Shoulder_L", "Shoulder_R", "Spine"),
        licence=BANDAI_LICENCE,
    ),
    SkeletonPreset(
        "lafan1",
        "Ubisoft LAFAN1 BVH (Hips, LeftUpLeg, LeftToe, Spine2 ...)",
        _lr(
            "Hips",
            ("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}Toe"),
            ("Spine2", "Neck", "Head"),
            ("{s}Arm", "{s}ForeArm", "{s}Hand"),
            "Left",
            "Right",
        ),
        signature=("Spine", "Spine1", "LeftShoulder", "RightShoulder"),
    ),
    SkeletonPreset(
        "mixamo",
        "Mixamo rig (mixamorig:Hips, mixamorig:LeftToeBase, Spine2 ...)",
        _lr(
            "Hips",
            ("{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase"),
            ("Spine2", "Neck", "Head"),
            ("{s}Arm", "{s}ForeArm", "{s}Hand"),
            "Left",
            "Right",
        ),
        signature=("Spine", "Spine1", "HeadTop_End", "LeftShoulder", "RightShoulder"),
    ),
    SkeletonPreset(
        "smpl",
        "SMPL / SMPL-X body joints (pelvis, left_hip, spine3, left_foot ...)",
        _lr(
            "pelvis",
            ("{s}_hip", "{s}_knee", "{s}_ankle", "{s}_foot"),
            ("spine3", "neck", "head"),
            ("{s}_shoulder", "{s}_elbow", "{s}_wrist"),
            "left",
            "right",
        ),
        signature=("spine1", "spine2", "left_collar", "right_collar"),
    ),
)

PRESET_NAMES: tuple[str, ...] = tuple(p.name for p in PRESETS)
_BY_NAME = {p.name: p for p in PRESETS}


def get_preset(name: str) -> SkeletonPreset:
    """The preset called ``name`` (case-insensitive).

    Raises:
        UnknownJointError: no preset has that name.
    """
    preset = _BY_NAME.get(name.lower())
    if preset is None:
        raise UnknownJointError(f"unknown skeleton preset '{name}'; expected one of {list(PRESET_NAMES)}")
    return preset


def missing_joints(preset: SkeletonPreset, joint_names: Sequence[str]) -> list[str]:
    """Source names of ``preset`` not found in ``joint_names`` (normalised comparison)."""
    have = {normalise_name(n) for n in joint_names}
    return [n for n in preset.joints if normalise_name(n) not in have]


def _describe(joint_names: Sequence[str], limit: int = 40) -> str:
    names = list(joint_names)
    text = ", ".join(names[:limit])
    return text + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def detect_preset(joint_names: Sequence[str], where: str = "") -> SkeletonPreset:
    """The preset whose 18 names are all present, ranked by signature names when several are.

    A clip whose joints are exactly ``CANONICAL_JOINTS`` is "canonical".

    Raises:
        UnknownJointError: no preset matches; the message lists the joints found and the closest
            preset with its missing names.
    """
    if tuple(joint_names) == CANONICAL_JOINTS:
        return _BY_NAME["canonical"]
    have = {normalise_name(n) for n in joint_names}
    full = [p for p in PRESETS if not missing_joints(p, joint_names)]
    if full:
        return max(full, key=lambda p: sum(normalise_name(s) in have for s in p.signature))
    closest = min(PRESETS, key=lambda p: len(missing_joints(p, joint_names)))
    prefix = f"{where}: " if where else ""
    raise UnknownJointError(
        f"{prefix}joint names match no skeleton preset {list(PRESET_NAMES)}; found joints: "
        f"{_describe(joint_names)}; closest preset '{closest.name}' misses "
        f"{missing_joints(closest, joint_names)}"
    )


def resolve_preset(
    joint_names: Sequence[str], preset: str | SkeletonPreset | None, where: str = ""
) -> SkeletonPreset:
    """The preset to use: detected when ``preset`` is None, else the named one checked for completeness.

    Raises:
        UnknownJointError: unknown preset name, or the named preset's joints are not all present.
    """
    if preset is None:
        return detect_preset(joint_names, where)
    chosen = get_preset(preset) if isinstance(preset, str) else preset
    missing = missing_joints(chosen, joint_names)
    if missing:
        prefix = f"{where}: " if where else ""
        raise UnknownJointError(
            f"{prefix}skeleton preset '{chosen.name}' needs joints {missing} that the clip lacks; "
            f"found joints: {_describe(joint_names)}"
        )
    return chosen


def joint_indices(preset: SkeletonPreset, joint_names: Sequence[str]) -> list[int]:
    """Index in ``joint_names`` of each canonical joint's source joint (CANONICAL_JOINTS order)."""
    index: dict[str, int] = {}
    for i, n in enumerate(joint_names):
        index.setdefault(normalise_name(n), i)
    return [index[normalise_name(n)] for n in preset.joints]
