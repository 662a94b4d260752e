"""BVH reader: hierarchy, motion channels, forward kinematics, units and axes.

The reader follows the BVH conventions used by the CMU (cgspeed MotionBuilder / 3dsMax / DAZ) and
Bandai Namco files:

- rotation channels compose in the order they are declared: ``Zrotation Yrotation Xrotation`` means
  ``R_local = Rz(z) @ Ry(y) @ Rx(x)`` (angles in degrees), per joint, so mixed orders are fine;
- a joint's position channels (``Xposition`` ...) replace the matching component of its OFFSET
  (Bandai Namco files have them on every joint; most files only on the root);
- ``p_world[j] = p_world[parent] + R_world[parent] @ t_j`` and ``R_world[j] = R_world[parent] @ R_local[j]``;
- BVH is y up; the clip returned by :func:`read_bvh` is z up and right-handed, with
  ``(x, y, z)_wbr = (z, x, y)_bvh``: a character facing +z in the file faces +x, its left (+x in
  the file) is +y.

Units are detected from the body height (see :func:`estimate_height` and :data:`UNIT_SCALES`).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wbr.errors import ClipFormatError
from wbr.types import HumanClip

log = logging.getLogger(__name__)

#: Length unit name -> metres per file unit. "cmu" is the CMU ASF unit (1/0.45 inch);
#: "daz-scaled" the DAZ figure divided by 128 (CMU 60_10 / 61_10 conversions).
UNIT_SCALES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.056444,
    "daz-scaled": 1.28,
}

#: Body height (metres) the unit detection aims at; candidates are ranked by |log(h * s / this)|.
TYPICAL_HEIGHT_M = 1.7
#: Range of plausible detected heights (metres); outside it the detection logs a warning.
PLAUSIBLE_HEIGHT_M = (1.0, 2.3)

#: A root rotation change above this between frames 0 and 1 (degrees) marks a reset frame 0.
ROOT_RESET_JUMP_DEG = 10.0

_ROTATION_AXES = {"Xrotation": 0, "Yrotation": 1, "Zrotation": 2}
_POSITION_AXES = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
_KNOWN_CHANNELS = frozenset(_ROTATION_AXES) | frozenset(_POSITION_AXES)


@dataclass(frozen=True)
class BvhSkeleton:
    """The HIERARCHY section of a BVH file.

    Attributes:
        names: (J,) joint names in declaration order; End Sites are named ``<parent>_end``.
        parents: (J,) parent index, -1 for the root; parents precede children.
        offsets: (J, 3) OFFSET of each joint in its parent's frame (file units, file axes).
        channels: per joint, its channel names in file order (End Sites have none).
        is_end_site: (J,) True for End Sites.
    """

    names: tuple[str, ...]
    parents: NDArray[np.int64]
    offsets: NDArray[np.float64]
    channels: tuple[tuple[str, ...], ...]
    is_end_site: NDArray[np.bool_]

    @property
    def num_channels(self) -> int:
        """Total number of channel values per frame."""
        return sum(len(c) for c in self.channels)


@dataclass(frozen=True)
class BvhData:
    """A parsed BVH file, values as written (file units, file axes, degrees).

    Attributes:
        skeleton: the hierarchy.
        values: (T, C) channel values per frame, C = ``skeleton.num_channels``.
        frame_time_s: the header's Frame Time (seconds per frame, > 0).
        path: the file it came from.
    """

    skeleton: BvhSkeleton
    values: NDArray[np.float64]
    frame_time_s: float
    path: str

    @property
    def fps(self) -> float:
        """Frame rate from the header: 1 / Frame Time, snapped to the nearest integer when within 0.01 %.

        Headers write Frame Time with 5-7 digits (``.0083333`` is 120.0005 fps; 60_10's ``0.008333``
        is 120.005): the snap undoes that truncation only, it never changes a stated rate.
        """
        fps = 1.0 / self.frame_time_s
        nearest = round(fps)
        return float(nearest) if nearest > 0 and abs(fps - nearest) <= 1e-4 * fps else fps


class _Tokens:
    """Whitespace tokens of the hierarchy with their 1-based line numbers."""

    def __init__(self, lines: list[str], where: str) -> None:
        self.items: list[tuple[str, int]] = []
        for lineno, line in enumerate(lines, start=1):
            for tok in line.split():
                self.items.append((tok, lineno))
        self.pos = 0
        self.where = where
        self.last_line = len(lines)

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def line(self) -> int:
        if self.pos < len(self.items):
            return self.items[self.pos][1]
        return self.last_line

    def next(self, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise ClipFormatError(
                f"{self.where}: file truncated at line {self.last_line}: "
                f"expected {expected}, found end of file"
            )
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        tok, lineno = self.next(f"'{word}'")
        if tok != word:
            raise ClipFormatError(f"{self.where}, line {lineno}: expected '{word}', found '{tok}'")
        return lineno

    def number(self, field: str) -> float:
        tok, lineno = self.next(f"a number ({field})")
        try:
            value = float(tok)
        except ValueError:
            raise ClipFormatError(
                f"{self.where}, line {lineno}: field {field} expects a number, found '{tok}'"
            ) from None
        if not math.isfinite(value):
            raise ClipFormatError(f"{self.where}, line {lineno}: field {field} must be finite, found '{tok}'")
        return value


def _parse_hierarchy(tokens: _Tokens) -> BvhSkeleton:
    where = tokens.where
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: list[bool] = []

    def parse_joint(parent: int, kind: str) -> None:
        if kind == "End":
            tokens.expect("Site")
            name = f"{names[parent]}_end"
        else:
            tok, lineno = tokens.next(f"a name after {kind}")
            if tok in ("{", "}"):
                raise ClipFormatError(
                    f"{where}, line {lineno}: expected a joint name after {kind}, found '{tok}'"
                )
            name = tok
        index = len(names)
        names.append(name)
        parents.append(parent)
        end_sites.append(kind == "End")
        channels.append(())
        offsets.append((0.0, 0.0, 0.0))
        tokens.expect("{")
        seen_offset = False
        while True:
            tok, lineno = tokens.next(f"OFFSET, CHANNELS, JOINT, End Site or '}}' in joint '{name}'")
            if tok == "}":
                break
            if tok == "OFFSET":
                x, y, z = (tokens.number(f"OFFSET of '{name}'") for _ in range(3))
                offsets[index] = (x, y, z)
                seen_offset = True
            elif tok == "CHANNELS" and kind != "End":
                count_tok, count_line = tokens.next(f"the channel count of '{name}'")
                try:
                    count = int(count_tok)
                except ValueError:
                    raise ClipFormatError(
                        f"{where}, line {count_line}: CHANNELS of '{name}' expects a count, "
                        f"found '{count_tok}'"
                    ) from None
                if count < 0 or count > 6:
                    raise ClipFormatError(
                        f"{where}, line {count_line}: CHANNELS of '{name}' expects 0 to 6 channels, "
                        f"found {count}"
                    )
                chans = []
                for _ in range(count):
                    ch, ch_line = tokens.next(f"a channel name of '{name}'")
                    if ch not in _KNOWN_CHANNELS:
                        raise ClipFormatError(
                            f"{where}, line {ch_line}: unknown channel '{ch}' in joint '{name}'; "
                            f"expected one of {sorted(_KNOWN_CHANNELS)}"
                        )
                    chans.append(ch)
                if len(set(chans)) != len(chans):
                    raise ClipFormatError(
                        f"{where}, line {count_line}: joint '{name}' repeats a channel: {chans}"
                    )
                channels[index] = tuple(chans)
            elif tok in ("JOINT", "End") and kind != "End":
                parse_joint(index, tok)
            else:
                raise ClipFormatError(
                    f"{where}, line {lineno}: unexpected '{tok}' in joint '{name}'; "
                    "expected OFFSET, CHANNELS, JOINT, End Site or '}'"
                )
        if not seen_offset:
            raise ClipFormatError(f"{where}: joint '{name}' has no OFFSET")

    tok = tokens.peek()
    if tok != "ROOT":
        found = "end of file" if tok is None else f"'{tok}'"
        raise ClipFormatError(
            f"{where}, line {tokens.line()}: empty hierarchy: expected 'ROOT' after HIERARCHY, found {found}"
        )
    tokens.next("ROOT")
    parse_joint(-1, "ROOT")
    if tokens.peek() == "ROOT":
        raise ClipFormatError(
            f"{where}, line {tokens.line()}: more than one ROOT; wbr reads single-root files"
        )
    return BvhSkeleton(
        names=tuple(names),
        parents=np.asarray(parents, dtype=np.int64),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        is_end_site=np.asarray(end_sites, dtype=bool),
    )


def parse_bvh(path: str | os.PathLike[str]) -> BvhData:
    """Read a BVH file without interpreting it (no FK, no units, no axes change).

    Accepts LF and CRLF line endings and any whitespace layout in the hierarchy.

    Raises:
        ClipFormatError: unreadable, truncated or malformed file, with file and line number.
    """
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError as exc:
        raise ClipFormatError(f"{where}: file not found") from exc
    except OSError as exc:
        raise ClipFormatError(f"{where}: cannot read ({exc})") from exc
    lines = text.splitlines()
    motion_line = next((i for i, line in enumerate(lines) if line.strip() == "MOTION"), None)
    header = lines if motion_line is None else lines[:motion_line]
    tokens = _Tokens(header, where)
    if tokens.peek() != "HIERARCHY":
        found = "an empty file" if tokens.peek() is None else f"'{tokens.peek()}'"
        raise ClipFormatError(
            f"{where}, line {tokens.line()}: expected 'HIERARCHY' at the start, found {found}"
        )
    tokens.next("HIERARCHY")
    if motion_line is None:
        # Parse what is there first, so a file cut inside the hierarchy says so.
        _parse_hierarchy(tokens)
        raise ClipFormatError(
            f"{where}: missing MOTION section after the hierarchy (file ends at line {len(lines)})"
        )
    skeleton = _parse_hierarchy(tokens)
    if tokens.peek() is not None:
        raise ClipFormatError(
            f"{where}, line {tokens.line()}: unexpected '{tokens.peek()}' after the hierarchy; "
            "expected MOTION"
        )
    values, frame_time = _parse_motion(lines, motion_line, skeleton.num_channels, where)
    return BvhData(skeleton=skeleton, values=values, frame_time_s=frame_time, path=where)


def _header_value(lines: list[str], i: int, key: str, where: str) -> tuple[str, int]:
    """Find the next non-empty line, check it starts with ``key``; return its value and next index."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise ClipFormatError(f"{where}: file truncated after MOTION: expected '{key}', found end of file")
    line = lines[i].strip()
    if not line.startswith(key):
        raise ClipFormatError(f"{where}, line {i + 1}: expected '{key} <value>', found '{line[:40]}'")
    return line[len(key) :].strip(), i + 1


def _parse_motion(
    lines: list[str], motion_line: int, num_channels: int, where: str
) -> tuple[NDArray[np.float64], float]:
    frames_txt, i = _header_value(lines, motion_line + 1, "Frames:", where)
    try:
        declared = int(frames_txt)
    except ValueError:
        raise ClipFormatError(
            f"{where}, line {i}: field Frames expects an integer, found '{frames_txt}'"
        ) from None
    time_txt, i = _header_value(lines, i, "Frame Time:", where)
    try:
        frame_time = float(time_txt)
    except ValueError:
        raise ClipFormatError(
            f"{where}, line {i}: field Frame Time expects a number, found '{time_txt}'"
        ) from None
    if not math.isfinite(frame_time) or frame_time <= 0:
        raise ClipFormatError(f"{where}, line {i}: field Frame Time must be > 0 seconds, found {time_txt}")
    if declared < 2:
        raise ClipFormatError(
            f"{where}, line {i - 1}: field Frames is {declared}; a clip needs at least 2 frames"
        )
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for lineno in range(i, len(lines)):
        parts = lines[lineno].split()
        if not parts:
            continue
        if len(parts) != num_channels:
            raise ClipFormatError(
                f"{where}, line {lineno + 1}: frame {len(rows)} has {len(parts)} channel values, "
                f"expected {num_channels} (the hierarchy's channel count)"
            )
        rows.append(parts)
        row_lines.append(lineno + 1)
    if len(rows) < declared:
        raise ClipFormatError(
            f"{where}: fewer frames than declared: header says Frames: {declared}, found {len(rows)} "
            "(file truncated?)"
        )
    if len(rows) > declared:
        log.warning(
            "%s: %d frame lines after the %d declared; ignoring them", where, len(rows) - declared, declared
        )
        rows, row_lines = rows[:declared], row_lines[:declared]
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        for r, parts in enumerate(rows):
            for c, tok in enumerate(parts):
                try:
                    float(tok)
                except ValueError:
                    raise ClipFormatError(
                        f"{where}, line {row_lines[r]}: frame {r}, channel {c} expects a number, "
                        f"found '{tok}'"
                    ) from None
        raise
    if not np.all(np.isfinite(values)):
        r, c = np.argwhere(~np.isfinite(values))[0]
        raise ClipFormatError(
            f"{where}, line {row_lines[r]}: frame {r}, channel {c} must be finite, found {values[r, c]}"
        )
    return values, frame_time


def _axis_rotations(angles_deg: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    """(T,) angles in degrees about axis 0/1/2 -> (T, 3, 3) rotation matrices."""
    a = np.deg2rad(angles_deg)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((a.shape[0], 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def forward_kinematics(
    skeleton: BvhSkeleton, values: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World positions and orientations of every joint, vectorised over frames.

    Args:
        skeleton: the hierarchy.
        values: (T, C) channel values (file units, degrees).

    Returns:
        positions (T, J, 3) in file units and file axes, and world rotations (T, J, 3, 3).
    """
    t = values.shape[0]
    j_count = len(skeleton.names)
    positions = np.zeros((t, j_count, 3))
    rotations = np.zeros((t, j_count, 3, 3))
    col = 0
    for j in range(j_count):
        trans = np.broadcast_to(skeleton.offsets[j], (t, 3)).copy()
        rot: NDArray[np.float64] | None = None
        for name in skeleton.channels[j]:
            v = values[:, col]
            col += 1
            if name in _POSITION_AXES:
                trans[:, _POSITION_AXES[name]] = v
            else:
                r = _axis_rotations(v, _ROTATION_AXES[name])
                rot = r if rot is None else rot @ r
        if rot is None:
            rot = np.broadcast_to(np.eye(3), (t, 3, 3))
        p = skeleton.parents[j]
        if p < 0:
            positions[:, j] = trans
            rotations[:, j] = rot
        else:
            positions[:, j] = positions[:, p] + np.einsum("tab,tb->ta", rotations[:, p], trans)
            rotations[:, j] = rotations[:, p] @ rot
    return positions, rotations


def detect_rest_frames(values: NDArray[np.float64], skeleton: BvhSkeleton, max_frames: int = 3) -> int:
    """Number of leading calibration frames to drop (CMU T-pose, 07_12's zero frame, DAZ reset frame).

    Two kinds of leading frame are calibration, not motion:

    - every rotation value is a whole number of degrees (the converters write 0, 21, -16 ...;
      recorded motion never does) and the pose jumps to the next frame (mean rotation change
      > 2 degrees): the MotionBuilder T-pose, and 07_12's all-zero second frame;
    - frame 0's root rotation is exactly (0, 0, 0) and frame 1's differs by more than
      ``ROOT_RESET_JUMP_DEG`` in some channel: the DAZ conversions 10_01..10_03 reset the root
      orientation in frame 0 (heading jumps 37-50 degrees in 1/120 s).

    Never drops a frame of a clip whose frames are all whole-degree, nor so many that fewer than 2
    frames remain.
    """
    flat = [ch for chans in skeleton.channels for ch in chans]
    rot_cols = [c for c, name in enumerate(flat) if name in _ROTATION_AXES]
    if not rot_cols or values.shape[0] < 3:
        return 0
    rot = values[:, rot_cols]
    whole = np.all(np.abs(rot - np.round(rot)) < 1e-6, axis=1)
    n = 0
    while n < min(max_frames, values.shape[0] - 2) and whole[n]:
        n += 1
    if n > 0 and not whole[n]:
        jump = float(np.mean(np.abs(rot[n - 1] - rot[n])))
        if jump > 2.0:
            return n
    root_rot = [c for c in range(len(skeleton.channels[0])) if skeleton.channels[0][c] in _ROTATION_AXES]
    if root_rot and not np.all(whole):
        r = values[:2, root_rot]
        if np.all(r[0] == 0.0) and float(np.max(np.abs(r[1] - r[0]))) > ROOT_RESET_JUMP_DEG:
            return 1
    return 0


def estimate_height(positions: NDArray[np.float64], up_axis: int = 1) -> float:
    """Body height in the positions' units: median over frames of the vertical joint extent.

    The extent runs from the lowest joint (toe / toe end site) to the highest (head end site),
    which for a standing human is within about 10 % of the stature; the median makes jumps,
    crouches and raised arms in part of the clip harmless.

    Args:
        positions: (T, J, 3) joint positions.
        up_axis: index of the vertical axis (1 for BVH's y up).
    """
    y = positions[..., up_axis]
    return float(np.median(y.max(axis=1) - y.min(axis=1)))


def resolve_scale(units: str | float | None, height_raw: float, where: str = "") -> tuple[float, str]:
    """Metres per file unit from a unit name, a number, or ``None``/"auto" (detected from height).

    Returns:
        (scale, name) where name is the unit name, "auto:<name>" when detected, or "x<scale>".

    Raises:
        ClipFormatError: unknown unit name or non-positive scale.
    """
    if units is None or (isinstance(units, str) and units.lower() == "auto"):
        if not (height_raw > 0 and math.isfinite(height_raw)):
            raise ClipFormatError(f"{where}: cannot detect units: the skeleton has no vertical extent")
        name = min(UNIT_SCALES, key=lambda k: abs(math.log(height_raw * UNIT_SCALES[k] / TYPICAL_HEIGHT_M)))
        h = height_raw * UNIT_SCALES[name]
        if not PLAUSIBLE_HEIGHT_M[0] <= h <= PLAUSIBLE_HEIGHT_M[1]:
            log.warning(
                "%s: detected units '%s' give a body height of %.2f m; pass units= to override",
                where,
                name,
                h,
            )
        return UNIT_SCALES[name], f"auto:{name}"
    if isinstance(units, str):
        key = units.lower()
        if key in UNIT_SCALES:
            return UNIT_SCALES[key], key
        try:
            units = float(units)
        except ValueError:
            raise ClipFormatError(
                f"{where}: unknown units '{units}'; expected one of {sorted(UNIT_SCALES)}, 'auto' or a number"
            ) from None
    scale = float(units)
    if not (scale > 0 and math.isfinite(scale)):
        raise ClipFormatError(f"{where}: units scale must be a positive number, found {units}")
    return scale, f"x{scale:g}"


#: (x, y, z)_wbr = Y_UP_TO_Z_UP @ (x, y, z)_bvh: a proper rotation (det +1) taking +y to +z.
Y_UP_TO_Z_UP: NDArray[np.float64] = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class BvhImport:
    """What :func:`read_bvh_full` found, beside the clip.

    Attributes:
        clip: the raw-skeleton clip (metres, z up).
        scale: metres per file unit used.
        units: unit name ("auto:cmu", "cm", "x0.5" ...).
        height_m: body height estimate (metres, see :func:`estimate_height`).
        dropped_frames: number of leading calibration frames dropped.
        header_fps: the frame rate the file's header states.
    """

    clip: HumanClip
    scale: float
    units: str
    height_m: float
    dropped_frames: int
    header_fps: float


def read_bvh_full(
    path: str | os.PathLike[str],
    *,
    units: str | float | None = None,
    fps: float | None = None,
    keep_tpose: bool = False,
    include_end_sites: bool = True,
) -> BvhImport:
    """Read a BVH file into a raw-skeleton clip (all joints, metres, z up) plus what was detected.

    Args:
        path: the .bvh file.
        units: "auto"/None (detect from body height), a name of :data:`UNIT_SCALES`, or metres
            per file unit.
        fps: frame rate override (the header can be wrong: CMU 60_10/61_10 say 120, were 60).
        keep_tpose: keep leading calibration frames (see :func:`detect_rest_frames`).
        include_end_sites: keep End Sites as joints named ``<parent>_end``.

    Raises:
        ClipFormatError: malformed file, or fewer than 2 frames left.
    """
    where = str(path)
    data = parse_bvh(path)
    values = data.values
    dropped = 0 if keep_tpose else detect_rest_frames(values, data.skeleton)
    if dropped:
        log.info("%s: dropping %d leading calibration frame(s)", where, dropped)
        values = values[dropped:]
    pos_raw, _ = forward_kinematics(data.skeleton, values)
    height_raw = estimate_height(pos_raw, up_axis=1)
    scale, unit_name = resolve_scale(units, height_raw, where)
    keep = np.arange(len(data.skeleton.names))
    if not include_end_sites:
        keep = keep[~data.skeleton.is_end_site]
    remap = -np.ones(len(data.skeleton.names), dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    parents = np.array([remap[p] if p >= 0 else -1 for p in data.skeleton.parents[keep]], dtype=np.int64)
    positions = (pos_raw[:, keep] * scale) @ Y_UP_TO_Z_UP.T
    if fps is not None:
        if not (fps > 0 and math.isfinite(fps)):
            raise ClipFormatError(f"{where}: fps override must be > 0, found {fps}")
        out_fps = float(fps)
    else:
        out_fps = data.fps
    clip = HumanClip(
        positions=positions,
        joint_names=tuple(data.skeleton.names[k] for k in keep),
        parents=parents,
        fps=out_fps,
        skeleton="unknown",
        source=Path(where).name,
    )
    return BvhImport(clip, scale, unit_name, height_raw * scale, dropped, data.fps)


def read_bvh(
    path: str | os.PathLike[str],
    *,
    units: str | float | None = None,
    fps: float | None = None,
    keep_tpose: bool = False,
    include_end_sites: bool = True,
) -> HumanClip:
    """Read a BVH file into a raw-skeleton :class:`HumanClip` (metres, z up); see :func:`read_bvh_full`."""
    return read_bvh_full(
        path, units=units, fps=fps, keep_tpose=keep_tpose, include_end_sites=include_end_sites
    ).clip
