"""BVH reader: hand-computed forward kinematics, channel orders, position channels, units, axes,
calibration-frame dropping and every malformed-input error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbr.errors import ClipFormatError
from wbr.io.bvh import (
    UNIT_SCALES,
    Y_UP_TO_Z_UP,
    forward_kinematics,
    parse_bvh,
    read_bvh,
    read_bvh_full,
)

DATA = Path(__file__).parent / "data"

# A stick figure with CMU MotionBuilder names, y up, facing +z, left at +x. Offsets in metres.
STICK: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("LeftUpLeg", "Hips", (0.09, -0.05, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -0.42, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -0.40, 0.0)),
    ("LeftToeBase", "LeftFoot", (0.0, -0.06, 0.12)),
    ("RightUpLeg", "Hips", (-0.09, -0.05, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -0.42, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -0.40, 0.0)),
    ("RightToeBase", "RightFoot", (0.0, -0.06, 0.12)),
    ("Spine", "Hips", (0.0, 0.15, 0.0)),
    ("Neck", "Spine", (0.0, 0.30, 0.0)),
    ("Head", "Neck", (0.0, 0.10, 0.0)),
    ("LeftArm", "Spine", (0.17, 0.27, 0.0)),
    ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0)),
    ("RightArm", "Spine", (-0.17, 0.27, 0.0)),
    ("RightForeArm", "RightArm", (-0.28, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-0.25, 0.0, 0.0)),
)
END_SITES = {"LeftToeBase": (0.0, 0.0, 0.05), "RightToeBase": (0.0, 0.0, 0.05), "Head": (0.0, 0.18, 0.0)}
HIPS_HEIGHT_M = 0.93  # legs: 0.05 + 0.42 + 0.40 + 0.06
STICK_HEIGHT_M = 1.66  # toe at y = 0 up to the head End Site
NUM_CHANNELS = 6 + 3 * (len(STICK) - 1)


def stick_bvh(
    scale: float = 0.01,
    frames: int = 5,
    tpose: bool = True,
    names: dict[str, str] | None = None,
    line_end: str = "\n",
) -> str:
    """The stick figure as BVH text in units of ``scale`` metres; frame 0 a whole-degree T-pose."""
    names = names or {}
    k = 1.0 / scale
    lines = ["HIERARCHY"]

    def emit(joint: str, depth: int) -> None:
        ind = "  " * depth
        name, parent, off = next(s for s in STICK if s[0] == joint)
        kind = "ROOT" if parent is None else "JOINT"
        lines.append(f"{ind}{kind} {names.get(name, name)}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {off[0] * k:.6f} {off[1] * k:.6f} {off[2] * k:.6f}")
        chans = (
            "6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            if parent is None
            else ("3 Zrotation Yrotation Xrotation")
        )
        lines.append(f"{ind}  CHANNELS {chans}")
        for child in (s[0] for s in STICK if s[1] == joint):
            emit(child, depth + 1)
        if joint in END_SITES:
            e = END_SITES[joint]
            lines.extend(
                [
                    f"{ind}  End Site",
                    f"{ind}  {{",
                    f"{ind}    OFFSET {e[0] * k:.6f} {e[1] * k:.6f} {e[2] * k:.6f}",
                    f"{ind}  }}",
                ]
            )
        lines.append(f"{ind}}}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: .0083333"]
    rng = np.random.default_rng(0)
    for f in range(frames):
        if f == 0 and tpose:
            rot = np.zeros(NUM_CHANNELS - 3)
            rot[3 * 11] = 21.0  # a whole-degree calibration pose, like the CMU converter writes
            root = [0.0, HIPS_HEIGHT_M * k, 0.0]
        else:
            rot = rng.uniform(-8.0, 8.0, NUM_CHANNELS - 3) + 0.25
            root = [0.1 * f * k, HIPS_HEIGHT_M * k, 0.02 * f * k]
        lines.append(" ".join(f"{v:.5f}" for v in [*root, *rot]))
    return line_end.join(lines) + line_end


def write(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode())
    return path


# --- forward kinematics, hand-computed ------------------------------------------------------------


def test_chain_rotated_about_z() -> None:
    data = parse_bvh(DATA / "chain_z90.bvh")
    assert data.skeleton.names == ("A", "B", "B_end")
    assert data.fps == pytest.approx(2.0)
    pos, rot = forward_kinematics(data.skeleton, data.values)
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], atol=1e-12)
    # root rotated 90 deg about z: the chain points along +y
    np.testing.assert_allclose(pos[1], [[0, 0, 0], [0, 1, 0], [0, 2, 0]], atol=1e-12)
    # root translated to (2, 3, 4), both joints rotated 90 deg: B at (2, 4, 4), end folded back
    np.testing.assert_allclose(pos[2], [[2, 3, 4], [2, 4, 4], [1, 4, 4]], atol=1e-12)
    np.testing.assert_allclose(rot[2, 2], [[-1, 0, 0], [0, -1, 0], [0, 0, 1]], atol=1e-12)


def test_rotation_order_is_the_declared_channel_order() -> None:
    # Same angles (90, 90, 90) on the joint; R = Rz Rx Ry vs Rz Ry Rx applied to the end offset (0, 0, 1).
    zxy = parse_bvh(DATA / "order_zxy.bvh")
    zyx = parse_bvh(DATA / "order_zyx.bvh")
    p_zxy, _ = forward_kinematics(zxy.skeleton, zxy.values)
    p_zyx, _ = forward_kinematics(zyx.skeleton, zyx.values)
    np.testing.assert_allclose(p_zxy[0, 2], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(p_zyx[0, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(p_zxy[1, 2], [0, 0, 1], atol=1e-12)


def test_position_channels_replace_the_offset_and_crlf() -> None:
    data = parse_bvh(DATA / "six_channels_crlf.bvh")
    assert data.fps == 30.0  # 1 / 0.0333333 snapped
    pos, _ = forward_kinematics(data.skeleton, data.values)
    # Hips OFFSET (5, 5, 5) is replaced by its position channels (1, 0, 0); Tip's Yposition 3
    # replaces the offset's y (2) and keeps its x, z.
    np.testing.assert_allclose(pos[0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pos[0, 2], [1, 3, 0], atol=1e-12)
    np.testing.assert_allclose(pos[1, 2], [-2, 0, 0], atol=1e-12)  # Hips rotated 90 deg about z


def test_end_sites_optional_and_y_up_to_z_up() -> None:
    clip = read_bvh(DATA / "chain_z90.bvh", units="m")
    assert clip.joint_names == ("A", "B", "B_end")
    np.testing.assert_array_equal(clip.parents, [-1, 0, 1])
    # (x, y, z)_wbr = (z, x, y)_bvh: frame 1's end site at y = 2 in the file is z = 2.
    np.testing.assert_allclose(clip.positions[1, 2], [0, 0, 2], atol=1e-12)
    np.testing.assert_allclose(clip.positions[2, 2], [4, 1, 4], atol=1e-12)
    no_end = read_bvh(DATA / "chain_z90.bvh", units="m", include_end_sites=False)
    assert no_end.joint_names == ("A", "B")
    assert np.isclose(np.linalg.det(Y_UP_TO_Z_UP), 1.0)


def test_stick_figure_axes_left_is_plus_y_forward_is_plus_x(tmp_path: Path) -> None:
    clip = read_bvh(write(tmp_path, stick_bvh()), keep_tpose=True)
    p = clip.positions[0]
    idx = {n: i for i, n in enumerate(clip.joint_names)}
    assert p[idx["LeftUpLeg"], 1] > p[idx["RightUpLeg"], 1]  # left at +y
    assert p[idx["LeftToeBase"], 0] > p[idx["LeftFoot"], 0]  # feet point +x
    assert p[idx["Head"], 2] > p[idx["Hips"], 2] > p[idx["LeftFoot"], 2]  # z up
    assert p[idx["Hips"], 2] == pytest.approx(HIPS_HEIGHT_M)


# --- units, frame rate, calibration frames --------------------------------------------------------


@pytest.mark.parametrize("unit", sorted(UNIT_SCALES))
def test_units_auto_detected_from_body_height(tmp_path: Path, unit: str) -> None:
    result = read_bvh_full(write(tmp_path, stick_bvh(scale=UNIT_SCALES[unit])))
    assert result.units == f"auto:{unit}"
    assert result.height_m == pytest.approx(STICK_HEIGHT_M, abs=0.08)
    assert result.clip.positions[:, 0, 2].max() == pytest.approx(HIPS_HEIGHT_M, abs=0.01)


def test_units_override_by_name_and_number(tmp_path: Path) -> None:
    path = write(tmp_path, stick_bvh(scale=0.01))
    by_name = read_bvh_full(path, units="m")
    assert by_name.scale == 1.0 and by_name.height_m == pytest.approx(166, abs=8)
    by_number = read_bvh_full(path, units=0.02)
    assert by_number.units == "x0.02"
    assert by_number.height_m == pytest.approx(2 * STICK_HEIGHT_M, abs=0.16)
    with pytest.raises(ClipFormatError, match="unknown units 'furlong'"):
        read_bvh_full(path, units="furlong")
    with pytest.raises(ClipFormatError, match="positive"):
        read_bvh_full(path, units=-1.0)


def test_tpose_frame_dropped_by_default_kept_on_request(tmp_path: Path) -> None:
    path = write(tmp_path, stick_bvh(frames=5, tpose=True))
    dropped = read_bvh_full(path)
    assert dropped.dropped_frames == 1 and dropped.clip.num_frames == 4
    kept = read_bvh_full(path, keep_tpose=True)
    assert kept.dropped_frames == 0 and kept.clip.num_frames == 5
    np.testing.assert_allclose(kept.clip.positions[1:], dropped.clip.positions)
    # no whole-degree leading frame: nothing dropped
    assert read_bvh_full(write(tmp_path, stick_bvh(tpose=False), "b.bvh")).dropped_frames == 0
    # a clip whose every frame is whole-degree (the chain fixture) is never trimmed
    assert read_bvh_full(DATA / "chain_z90.bvh").dropped_frames == 0


def test_second_all_zero_rest_frame_is_dropped_too(tmp_path: Path) -> None:
    text = stick_bvh(frames=6, tpose=True)
    lines = text.splitlines()
    first = lines.index("Frame Time: .0083333") + 1
    lines[first + 1] = " ".join(["0"] * NUM_CHANNELS)  # like CMU 07_12's second frame
    result = read_bvh_full(write(tmp_path, "\n".join(lines) + "\n"))
    assert result.dropped_frames == 2 and result.clip.num_frames == 4


def test_daz_root_reset_frame_is_dropped(tmp_path: Path) -> None:
    # DAZ 10_01..10_03: frame 0 has root rotation exactly 0, frame 1 turns the root by ~40 degrees.
    lines = stick_bvh(frames=5, tpose=False).splitlines()
    first = lines.index("Frame Time: .0083333") + 1
    for f, yaw in ((0, 0.0), (1, 40.25), (2, 40.5), (3, 40.75), (4, 41.0)):
        vals = lines[first + f].split()
        vals[3:6] = [f"{yaw:.5f}", "0", "0"] if f else ["0", "0", "0"]
        lines[first + f] = " ".join(vals)
    path = write(tmp_path, "\n".join(lines) + "\n")
    assert read_bvh_full(path).dropped_frames == 1
    assert read_bvh_full(path, keep_tpose=True).clip.num_frames == 5


def test_fps_from_header_and_override(tmp_path: Path) -> None:
    path = write(tmp_path, stick_bvh())
    assert read_bvh(path).fps == 120.0  # Frame Time .0083333 -> 120.0005, snapped
    assert read_bvh(path, fps=60.0).fps == 60.0
    with pytest.raises(ClipFormatError, match="fps"):
        read_bvh(path, fps=0.0)


def test_lf_and_crlf_give_the_same_clip(tmp_path: Path) -> None:
    lf = read_bvh(write(tmp_path, stick_bvh(line_end="\n"), "lf.bvh"))
    crlf = read_bvh(write(tmp_path, stick_bvh(line_end="\r\n"), "crlf.bvh"))
    np.testing.assert_array_equal(lf.positions, crlf.positions)


def test_two_thousand_frames_parse_and_fk(tmp_path: Path) -> None:
    clip = read_bvh(write(tmp_path, stick_bvh(frames=2000)))
    assert clip.positions.shape == (1999, len(STICK) + len(END_SITES), 3)
    assert np.all(np.isfinite(clip.positions))


# --- malformed input ------------------------------------------------------------------------------


def _motion_split(text: str) -> tuple[list[str], int]:
    lines = text.splitlines()
    return lines, lines.index("MOTION")


def _bad_variants() -> dict[str, tuple[str, str]]:
    good = stick_bvh(frames=4)
    lines, m = _motion_split(good)
    first = m + 3
    out: dict[str, tuple[str, str]] = {}
    out["truncated"] = ("\n".join(lines[: m - 20]), "truncated")
    out["no_motion"] = ("\n".join(lines[:m]), "missing MOTION")
    short = lines.copy()
    short[first + 1] = " ".join(short[first + 1].split()[:-1])
    out["channel_count"] = (
        "\n".join(short),
        rf"line {first + 2}: frame 1 has {NUM_CHANNELS - 1} channel values",
    )
    out["fewer_frames"] = (
        "\n".join(lines[:-1]),
        "fewer frames than declared: header says Frames: 4, found 3",
    )
    word = lines.copy()
    word[first + 2] = word[first + 2].replace(word[first + 2].split()[5], "abc", 1)
    out["non_numeric"] = ("\n".join(word), rf"line {first + 3}: .*expects a number, found 'abc'")
    nan = lines.copy()
    nan[first + 1] = nan[first + 1].replace(nan[first + 1].split()[7], "nan", 1)
    out["nan"] = ("\n".join(nan), rf"line {first + 2}: .*must be finite")
    for label, value in (("zero_frame_time", "0"), ("negative_frame_time", "-0.01")):
        ft = lines.copy()
        ft[m + 2] = f"Frame Time: {value}"
        out[label] = ("\n".join(ft), "Frame Time must be > 0")
    single = lines[: m + 1] + ["Frames: 1", lines[m + 2], lines[first]]
    out["single_frame"] = ("\n".join(single), "at least 2 frames")
    chan = good.replace(
        "CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation Wrotation", 1
    )
    out["unknown_channel"] = (chan, "unknown channel 'Wrotation'")
    out["empty_hierarchy"] = ("HIERARCHY\nMOTION\nFrames: 2\nFrame Time: 0.1\n\n\n", "empty hierarchy")
    out["empty_file"] = ("", "HIERARCHY")
    bad_offset = good.replace("OFFSET 0.000000 -42.000000 0.000000", "OFFSET 0.000000 x 0.000000", 1)
    out["bad_offset"] = (bad_offset, "OFFSET of 'LeftLeg' expects a number, found 'x'")
    return out


BAD = _bad_variants()


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_bvh_raises_clip_format_error_naming_the_file(tmp_path: Path, case: str) -> None:
    text, pattern = BAD[case]
    path = write(tmp_path, text, f"bad_{case}.bvh")
    with pytest.raises(ClipFormatError, match=pattern) as info:
        read_bvh(path)
    assert f"bad_{case}.bvh" in str(info.value)


def test_missing_file_raises_clip_format_error(tmp_path: Path) -> None:
    with pytest.raises(ClipFormatError, match="not found"):
        read_bvh(tmp_path / "absent.bvh")
