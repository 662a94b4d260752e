"""Plausibility checks on joint positions: every importer runs them before a clip reaches a solver.

A clip with a non-finite value, a joint far outside any capture volume or a bone no human has is
a broken file (a unit mix-up, an exporter overflow, a tracker losing a joint), and solving it
would only produce a trajectory that hides the cause. The error names the file, the frame and
the joint so the user can look at it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from wbr.errors import ClipFormatError

#: No joint of a recorded human is farther than this from the world origin (metres): capture
#: volumes are tens of metres, long AMASS/BVH walks a few hundred.
MAX_DISTANCE_M = 500.0
#: No human bone (parent joint to child joint, canonical or source skeleton) is longer (metres);
#: the longest, the thigh, is about 0.5 m.
MAX_BONE_M = 2.0


def check_positions(
    positions: NDArray[np.floating],
    joint_names: Sequence[str],
    where: str,
    parents: Sequence[int] | NDArray[np.integer] | None = None,
    *,
    field: str = "positions",
    hint: str = "",
    frame_offset: int = 0,
) -> None:
    """Raise ``ClipFormatError`` on the first non-finite, far-away or over-long-bone sample.

    Args:
        positions: (T, J, 3) joint positions (metres).
        joint_names: (J,) names used in the message.
        where: the file name (first word of the message).
        parents: (J,) parent index per joint (-1 root) to check bone lengths; None skips that check.
        field: the file's field or key the positions came from.
        hint: appended to the message (e.g. which unit option would fix a mm file).
        frame_offset: added to the frame index in messages (frames dropped before ``positions``, so
            the message counts the file's frames).
    """
    p = np.asarray(positions)
    suffix = f"; {hint}" if hint else ""

    def name(j: int) -> str:
        return str(joint_names[j]) if j < len(joint_names) else f"#{j}"

    finite = np.isfinite(p).all(axis=-1)
    if not finite.all():
        t, j = (int(v) for v in np.argwhere(~finite)[0])
        t_file = t + frame_offset
        raise ClipFormatError(
            f"{where}: {field} at frame {t_file}, joint '{name(j)}' is {p[t, j].tolist()} (not finite); "
            f"{int((~finite).sum())} sample(s) in all are NaN or infinite{suffix}"
        )
    # Scaled norm: 1e308-sized coordinates would overflow a plain one to inf.
    big = np.abs(p.astype(np.float64)).max(axis=-1, keepdims=True)
    safe = np.where(big > 0, big, 1.0)
    dist = np.linalg.norm(p / safe, axis=-1) * safe[..., 0]
    far = ~(dist <= MAX_DISTANCE_M)
    if far.any():
        t, j = (int(v) for v in np.argwhere(far)[0])
        raise ClipFormatError(
            f"{where}: {field} at frame {t + frame_offset}, joint '{name(j)}' is at "
            f"{np.array2string(p[t, j].astype(np.float64), precision=4)} m, {dist[t, j]:.4g} m from the origin "
            f"(more than {MAX_DISTANCE_M:g} m: a wrong unit or a corrupt value){suffix}"
        )
    if parents is None:
        return
    par = np.asarray(parents, dtype=np.int64)
    child = np.flatnonzero(par >= 0)
    if child.size == 0:
        return
    bones = np.linalg.norm(p[:, child].astype(np.float64) - p[:, par[child]].astype(np.float64), axis=-1)
    long = bones > MAX_BONE_M
    if long.any():
        t, k = (int(v) for v in np.argwhere(long)[0])
        c = int(child[k])
        raise ClipFormatError(
            f"{where}: {field} at frame {t + frame_offset}: the bone '{name(int(par[c]))}' -> '{name(c)}' is "
            f"{bones[t, k]:.3g} m long (no human bone is longer than {MAX_BONE_M:g} m: a wrong unit, "
            f"a swapped joint or a lost track){suffix}"
        )
