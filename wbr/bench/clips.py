"""The clips a benchmark runs: the shipped clips by default, or given files and directories.

Directories are searched as ``wbr batch`` searches them (``wbr.batch.inputs``: ``.bvh`` and
``.npz``, recursively); files are read as ``wbr solve`` reads them (``wbr.io.load.load_clip``).
A BVH may be resampled to a common rate, and any clip cut to its first seconds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from wbr.batch.inputs import CLIP_SUFFIXES, discover, is_clip_file
from wbr.errors import WbrError
from wbr.io.load import load_clip
from wbr.io.resample import resample_clip
from wbr.types import HumanClip

#: The shipped clips (``examples/clips/*.npz`` of the source tree).
SHIPPED_CLIPS = Path(__file__).resolve().parents[2] / "examples" / "clips"


class BenchInputError(WbrError):
    """A benchmark input names nothing, is not a clip, or holds no clip."""


@dataclass(frozen=True)
class BenchClip:
    """A clip as the benchmark solves it.

    Attributes:
        name: its file name below the input it came from (POSIX separators).
        path: the file.
        clip: the canonical clip, resampled and cut as asked.
        file_fps: the file's own frame rate (frames per second).
        file_frames: the file's frame count (after the importer dropped calibration frames).
    """

    name: str
    path: Path
    clip: HumanClip
    file_fps: float
    file_frames: int


def clip_files(inputs: tuple[str, ...] | list[str]) -> list[tuple[str, Path]]:
    """(name, path) of every clip named by ``inputs`` (the shipped clips when empty), in order.

    Raises:
        BenchInputError: an input that does not exist, a file that is not a ``.bvh`` / ``.npz``,
            a directory with no clip.
    """
    if not inputs:
        found = sorted(SHIPPED_CLIPS.glob("*.npz"))
        if not found:
            raise BenchInputError(f"{SHIPPED_CLIPS}: no shipped clips (*.npz) found; give clip files or directories")
        return [(p.name, p) for p in found]
    out: list[tuple[str, Path]] = []
    for spec in inputs:
        path = Path(spec)
        if path.is_dir():
            try:
                out.extend((c.rel.as_posix(), c.path) for c in discover([str(path)]))
            except WbrError as exc:
                raise BenchInputError(str(exc)) from exc
        elif path.is_file():
            if not is_clip_file(path):
                raise BenchInputError(f"{path}: not a clip file (expected {' or '.join(CLIP_SUFFIXES)})")
            out.append((path.name, path))
        else:
            raise BenchInputError(f"{path}: no such file or directory")
    return out


def load_bench_clip(name: str, path: Path, fps: float = 0.0, seconds: float = 0.0) -> BenchClip:
    """Read a clip as ``wbr solve`` does; a BVH resampled to ``fps`` (0: its own rate), then
    every clip cut to its first ``seconds`` (0: whole).

    Raises:
        ClipFormatError: the file is not a readable clip (``load_clip``), or the cut leaves
            fewer than 2 frames.
        ValueError: negative ``fps`` or ``seconds``.
    """
    if fps < 0 or seconds < 0:
        raise ValueError(f"fps and seconds must be >= 0 (0: the clip's own), found {fps}, {seconds}")
    clip = load_clip(path)
    file_fps, file_frames = clip.fps, clip.num_frames
    if fps > 0 and path.suffix.lower() == ".bvh":
        clip = resample_clip(clip, fps)
    if seconds > 0:
        frames = max(2, round(seconds * clip.fps) + 1)
        clip = dataclasses.replace(clip, positions=clip.positions[:frames])
    return BenchClip(name, path, clip, file_fps, file_frames)
