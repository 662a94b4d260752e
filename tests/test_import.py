"""Skeleton presets, canonical mapping, load_clip on CMU / Bandai files, shipped clips, ``wbr import``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.errors import ClipFormatError, UnknownJointError
from wbr.io.bvh import read_bvh
from wbr.io.canonical import SOLE_THICKNESS_M, to_canonical
from wbr.io.clip_npz import load_clip_npz, save_clip_npz
from wbr.io.load import import_clip, load_clip
from wbr.io.presets import CMU_ACKNOWLEDGEMENT, PRESETS, detect_preset, get_preset
from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX
from wbr.types import HumanClip

DATA = Path(__file__).parent / "data"
STICK = DATA / "stick_mb_cm.bvh"  # 18 MotionBuilder-named joints in cm, frame 0 a T-pose, 8 frames


def write(tmp_path: Path, text: str, name: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"

# One file of each conversion type in the mocap corpus (WBR_MOCAP_DIR): (path, preset, detected units).
REAL_FILES = (
    ("cmu/02_02.bvh", "cmu-mb", "auto:cmu"),  # MotionBuilder, CRLF, T-pose
    ("cmu/02_03.bvh", "cmu-mb", "auto:cmu"),  # MotionBuilder, LF
    ("cmu/01_01.bvh", "cmu-mb", "auto:cmu"),  # fairmotion copy
    ("cmu/131_02.bvh", "cmu-3dsmax", "auto:cmu"),  # 3dsMax, mixed ZXY/ZYX
    ("cmu/10_01.bvh", "cmu-daz", "auto:cm"),  # DAZ
    ("cmu/60_10.bvh", "cmu-daz", "auto:daz-scaled"),  # DAZ / 128
    ("bandai-namco-1/dataset-1_walk_normal_001.bvh", "bandai", "auto:cm"),  # 6 channels per joint
)


def _head_of_file(src: Path, dst: Path, frames: int) -> Path:
    """Copy the hierarchy and the first ``frames`` frames of a BVH (keeps the tests fast)."""
    lines = src.read_text().splitlines()
    m = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    start = m + 3
    dst.write_text(
        "\n".join([*lines[: m + 1], f"Frames: {frames}", lines[m + 2], *lines[start : start + frames]])
    )
    return dst


@pytest.mark.parametrize(("rel", "preset", "units"), REAL_FILES)
def test_real_files_detect_preset_units_and_plausible_body(
    tmp_path: Path, mocap_dir: Path, rel: str, preset: str, units: str
) -> None:
    src = mocap_dir / rel
    if not src.exists():
        pytest.skip(f"{rel} not found under WBR_MOCAP_DIR ({mocap_dir})")
    report = import_clip(_head_of_file(src, tmp_path / src.name, 40))
    assert report.preset == preset
    assert report.units == units
    clip = report.clip
    assert clip.joint_names == CANONICAL_JOINTS and clip.skeleton == "canonical"
    assert np.all(np.isfinite(clip.positions))
    assert 1.2 < report.height_m < 1.9  # head joint above the floor
    p = clip.positions
    feet = p[:, [JOINT_INDEX[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe")], 2].min(
        axis=1
    )
    assert np.percentile(feet, 5) == pytest.approx(SOLE_THICKNESS_M, abs=1e-9)
    assert np.all(p[:, JOINT_INDEX["head"], 2] > p[:, JOINT_INDEX["pelvis"], 2])
    # left is +y of right in the body frame: the left hip lies left of the walking/facing direction
    lr = p[:, JOINT_INDEX["left_hip"]] - p[:, JOINT_INDEX["right_hip"]]
    forward = np.cross(lr, [0.0, 0.0, 1.0])
    for side in ("left", "right"):
        toe = p[:, JOINT_INDEX[f"{side}_toe"]] - p[:, JOINT_INDEX[f"{side}_ankle"]]
        assert np.mean(np.sum(toe * forward, axis=1)) > 0  # feet point forward on average
    if preset.startswith("cmu"):
        assert "mocap.cs.cmu.edu" in clip.source and src.name in clip.source
    if preset == "bandai":
        assert "CC BY-NC 4.0" in clip.source


def test_cmu_tpose_dropped_and_fps_override(tmp_path: Path, mocap_dir: Path) -> None:
    src = mocap_dir / "cmu/07_12.bvh"
    if not src.exists():
        pytest.skip(f"cmu/07_12.bvh not found under WBR_MOCAP_DIR ({mocap_dir})")
    path = _head_of_file(src, tmp_path / "07_12.bvh", 30)
    assert import_clip(path).dropped_frames == 2  # T-pose + the all-zero frame
    assert load_clip(path, keep_tpose=True).num_frames == 30
    assert load_clip(path, fps=60.0).fps == 60.0


# --- presets on synthetic name lists ---------------------------------------------------------------


def _names(preset: str, prefix: str = "", extra: tuple[str, ...] = ()) -> list[str]:
    return [prefix + n for n in get_preset(preset).joints] + [prefix + n for n in extra]


@pytest.mark.parametrize(
    ("names", "expected"),
    [
        (_names("lafan1", extra=("Spine", "Spine1", "LeftShoulder", "RightShoulder")), "lafan1"),
        (_names("mixamo", "mixamorig:", ("Spine", "Spine1", "HeadTop_End", "LeftShoulder")), "mixamo"),
        (_names("cmu-mb", extra=("LHipJoint", "RHipJoint", "LowerBack", "Spine1", "Neck1")), "cmu-mb"),
        ([n.upper() for n in _names("cmu-daz", extra=("abdomen", "lCollar"))], "cmu-daz"),
        (_names("smpl", extra=("spine1", "spine2", "left_collar", "right_collar")), "smpl"),
        (list(CANONICAL_JOINTS), "canonical"),
    ],
)
def test_preset_detected_from_names(names: list[str], expected: str) -> None:
    assert detect_preset(names).name == expected


def test_preset_conventions() -> None:
    mb = get_preset("cmu-mb").mapping()
    assert mb["left_shoulder"] == "LeftArm"  # glenohumeral, not the MotionBuilder "LeftShoulder" clavicle
    assert get_preset("cmu-3dsmax").mapping()["left_shoulder"] == "LeftShoulder"
    assert get_preset("cmu-daz").mapping()["right_shoulder"] == "rShldr"
    assert get_preset("bandai").mapping()["left_shoulder"] == "UpperArm_L"
    assert {p.name for p in PRESETS} >= {
        "canonical",
        "cmu-mb",
        "cmu-3dsmax",
        "cmu-daz",
        "bandai",
        "lafan1",
        "mixamo",
        "smpl",
    }
    for p in PRESETS:
        assert len(p.joints) == len(CANONICAL_JOINTS)


def test_unknown_names_raise_with_found_joints_and_closest_preset() -> None:
    names = _names("bandai")
    names.remove("Toes_L")
    with pytest.raises(
        UnknownJointError, match=r"myclip\.bvh.*Hand_R.*closest preset 'bandai' misses \['Toes_L'\]"
    ):
        detect_preset(names, "myclip.bvh")


def test_unknown_bvh_skeleton_and_wrong_preset_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(UnknownJointError, match=r"chain_z90\.bvh.*found joints: A, B, B_end"):
        load_clip(DATA / "chain_z90.bvh")
    with pytest.raises(UnknownJointError, match=r"stick_mb_cm\.bvh: skeleton preset 'bandai' needs joints"):
        load_clip(STICK, skeleton="bandai")
    with pytest.raises(UnknownJointError, match="unknown skeleton preset 'nope'"):
        load_clip(STICK, skeleton="nope")


# --- canonical mapping, ground, npz inputs -------------------------------------------------------


def test_stick_bvh_to_canonical_positions_and_ground(tmp_path: Path) -> None:
    report = import_clip(STICK)
    assert report.preset == "cmu-mb" and report.units == "auto:cm" and report.dropped_frames == 1
    clip = report.clip
    np.testing.assert_array_equal(clip.parents, CANONICAL_PARENTS)
    assert clip.positions.shape == (7, 18, 3)
    named = import_clip(STICK, skeleton="cmu-mb").clip
    np.testing.assert_allclose(named.positions, clip.positions)
    # canonical joints are the same-named BVH joints, shifted to the ground
    raw = read_bvh(STICK)
    idx = [raw.joint_names.index(n) for n in get_preset("cmu-mb").joints]
    delta = clip.positions - raw.positions[:, idx]
    np.testing.assert_allclose(delta[..., :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(delta[..., 2], delta[0, 0, 2], atol=1e-12)


def test_to_canonical_ground_convention() -> None:
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(50, 18, 3))
    pos[:, :, 2] += 5.0
    clip = HumanClip(pos, CANONICAL_JOINTS, np.asarray(CANONICAL_PARENTS), 30.0, "canonical", "x")
    out = to_canonical(clip)
    feet = out.positions[:, [3, 4, 7, 8], 2].min(axis=1)
    assert np.percentile(feet, 5) == pytest.approx(SOLE_THICKNESS_M)
    np.testing.assert_allclose(out.positions[..., :2], pos[..., :2])  # x, y as recorded
    np.testing.assert_allclose(np.diff(out.positions[..., 2] - pos[..., 2]), 0.0, atol=1e-12)  # one shift
    kept = to_canonical(clip, ground=False)
    np.testing.assert_allclose(kept.positions, pos)


def test_smpl_positions_npz_loads_as_canonical(tmp_path: Path) -> None:
    walk = load_clip_npz(CLIPS / "walk.npz")
    smpl = get_preset("smpl")
    extra = ("spine1", "spine2", "left_collar", "right_collar")
    # SMPL-named joints at the canonical positions, shuffled, plus 4 unmapped joints
    order = np.random.default_rng(1).permutation(18)
    names = tuple(smpl.joints[i] for i in order) + extra
    pos = np.concatenate([walk.positions[:, order], walk.positions[:, [0, 0, 9, 9]]], axis=1)
    parents = np.zeros(22, dtype=np.int64)
    parents[int(np.where(order == 0)[0][0])] = -1
    path = tmp_path / "smpl.npz"
    save_clip_npz(HumanClip(pos, names, parents, 30.0, "smpl", "synthetic"), path)
    report = import_clip(path)
    assert report.preset == "smpl"
    np.testing.assert_allclose(report.clip.positions, walk.positions, atol=1e-5)


@pytest.mark.parametrize("name", ["walk", "gesture", "dance"])
def test_shipped_clips_are_canonical_and_pass_through(name: str) -> None:
    path = CLIPS / f"{name}.npz"
    raw = load_clip_npz(path)
    clip = load_clip(path)
    assert raw.skeleton == "canonical" and raw.joint_names == CANONICAL_JOINTS
    assert clip.fps == 30.0 and 3.0 <= clip.duration_s <= 6.0
    assert "mocap.cs.cmu.edu" in clip.source and CMU_ACKNOWLEDGEMENT in clip.source
    np.testing.assert_allclose(clip.positions, raw.positions, atol=1e-5)  # already grounded
    assert path.stat().st_size < 200_000
    assert 1.2 < np.median(clip.positions[:, JOINT_INDEX["head"], 2]) < 1.9


def test_unsupported_suffix(tmp_path: Path) -> None:
    path = tmp_path / "clip.fbx"
    path.write_text("x")
    with pytest.raises(ClipFormatError, match=r"clip\.fbx: unsupported clip format"):
        load_clip(path)


# --- CLI -------------------------------------------------------------------------------------------


def test_cli_import_writes_canonical_npz(tmp_path: Path) -> None:
    src = STICK
    out = tmp_path / "out.npz"
    result = CliRunner().invoke(cli, ["import", str(src), "-o", str(out), "--fps", "60"])
    assert result.exit_code == 0, result.output
    assert "7 frames at 60 fps" in result.output and "preset cmu-mb" in result.output
    assert "dropped 1 calibration frame" in result.output
    clip = load_clip_npz(out)
    assert clip.joint_names == CANONICAL_JOINTS and clip.fps == 60.0
    keep = CliRunner().invoke(cli, ["import", str(src), "-o", str(out), "--keep-tpose", "--units", "0.01"])
    assert keep.exit_code == 0, keep.output
    assert load_clip_npz(out).num_frames == 8


def test_cli_help() -> None:
    result = CliRunner().invoke(cli, ["import", "--help"])
    assert result.exit_code == 0
    for word in ("--skeleton", "--units", "--fps", "--keep-tpose", "cmu"):
        assert word in result.output


@pytest.mark.parametrize(
    ("make", "args", "message"),
    [
        ("truncated", [], "truncated"),
        ("unknown_joints", [], "match no skeleton preset"),
        ("stick", ["--skeleton", "bandai"], "needs joints"),
        ("stick", ["--units", "parsec"], "unknown units"),
        ("missing", [], "not found"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(
    tmp_path: Path, make: str, args: list[str], message: str
) -> None:
    good = STICK.read_text()
    src = {
        "truncated": lambda: write(tmp_path, good[: len(good) // 3], "bad.bvh"),
        "unknown_joints": lambda: DATA / "chain_z90.bvh",
        "stick": lambda: STICK,
        "missing": lambda: tmp_path / "absent.bvh",
    }[make]()
    out = tmp_path / "out.npz"
    result = CliRunner().invoke(cli, ["import", str(src), "-o", str(out), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert not out.exists()
    assert not list(tmp_path.glob(".out.npz*"))  # no temporary left behind
