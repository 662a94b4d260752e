"""The clips a batch reads: files, directories (recursive), globs and text manifests of paths.

Every clip keeps its place in the input tree: its path relative to the common root of the
inputs (a directory is its own root, a file's root is its folder), which the outputs mirror
under ``OUTDIR/<robot>/``.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from wbr.errors import WbrError

#: File suffixes read as clips (case-insensitive); any other existing file is a list of paths.
CLIP_SUFFIXES = (".bvh", ".npz")
_GLOB_CHARS = frozenset("*?[")


class BatchInputError(WbrError):
    """An input names nothing, holds no clips, or two inputs would write the same output."""


@dataclass(frozen=True)
class InputClip:
    """One clip file of the batch.

    Attributes:
        path: absolute path of the file.
        rel: its path below the inputs' common root (POSIX separators); the output mirrors it.
    """

    path: Path
    rel: PurePosixPath


def is_clip_file(path: Path) -> bool:
    """A file whose suffix is one of ``CLIP_SUFFIXES`` (hidden files are never clips)."""
    return path.suffix.lower() in CLIP_SUFFIXES and not path.name.startswith(".")


def _walk(directory: Path) -> list[Path]:
    """The clip files below ``directory``, recursively, sorted; hidden files and folders skipped."""
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(directory):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        found.extend(Path(dirpath) / n for n in sorted(filenames) if is_clip_file(Path(n)))
    return found


def _read_list(path: Path) -> list[str]:
    """Entries of a text manifest: one path per line, blank lines and ``#`` comments skipped.

    Relative entries are relative to the manifest's own folder.
    """
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchInputError(f"{path}: not a readable text list of clip paths ({exc})") from exc
    entries = []
    for line in lines:
        text = line.strip()
        if text and not text.startswith("#"):
            entries.append(text if os.path.isabs(text) else str(path.parent / text))
    return entries


def _expand(spec: str, *, in_list: Path | None) -> list[tuple[Path, Path]]:
    """(clip file, its root) pairs for one input; ``in_list`` is the manifest the entry came from."""
    where = f"{in_list}: entry {spec!r}" if in_list else f"input {spec!r}"
    path = Path(spec)
    if path.is_dir():
        clips = _walk(path)
        if not clips:
            raise BatchInputError(f"{where}: directory holds no {' or '.join(CLIP_SUFFIXES)} files")
        return [(c, path) for c in clips]
    if path.is_file():
        if is_clip_file(path):
            return [(path, path.parent)]
        if in_list is not None:
            raise BatchInputError(
                f"{where}: not a clip ({' or '.join(CLIP_SUFFIXES)}); a list of paths may not name another list"
            )
        entries = _read_list(path)
        if not entries:
            raise BatchInputError(f"{path}: the list of clip paths is empty")
        return [pair for entry in entries for pair in _expand(entry, in_list=path)]
    if _GLOB_CHARS & set(spec):
        matches = sorted(glob.glob(spec, recursive=True))
        pairs = [pair for m in matches for pair in _expand_match(Path(m))]
        if not pairs:
            raise BatchInputError(f"{where}: the pattern matches no {' or '.join(CLIP_SUFFIXES)} file")
        return pairs
    raise BatchInputError(f"{where}: no such file or directory")


def _expand_match(path: Path) -> list[tuple[Path, Path]]:
    """A glob match: a clip file, or a directory searched recursively; anything else is skipped."""
    if path.is_dir():
        return [(c, path) for c in _walk(path)]
    return [(path, path.parent)] if path.is_file() and is_clip_file(path) else []


def discover(inputs: Sequence[str], exclude: str | os.PathLike[str] | None = None) -> list[InputClip]:
    """Every clip named by ``inputs``, each once, in the order given (directories sorted).

    Args:
        inputs: clip files, directories (searched recursively), glob patterns (``**`` recursive)
            or text files listing such paths, one per line.
        exclude: a directory whose files are never inputs (the batch's OUTDIR, which may lie
            inside an input directory: its outputs are clip-like ``.npz`` files).

    Raises:
        BatchInputError: no inputs, an input that names nothing or holds no clip.
    """
    if not inputs:
        raise BatchInputError("no inputs: give clip files, directories, glob patterns or a list of paths")
    pairs: list[tuple[Path, Path]] = []
    seen: set[Path] = set()
    skip = None if exclude is None else Path(os.path.abspath(exclude))
    for spec in inputs:
        for clip, root in _expand(spec, in_list=None):
            absolute = Path(os.path.abspath(clip))
            if skip is not None and absolute.is_relative_to(skip):
                continue
            if absolute not in seen:
                seen.add(absolute)
                pairs.append((absolute, Path(os.path.abspath(root))))
    if not pairs:
        raise BatchInputError(f"no clips in {list(inputs)} outside OUTDIR {skip}")
    common = Path(os.path.commonpath([str(root) for _, root in pairs]))
    return [InputClip(path, PurePosixPath(path.relative_to(common).as_posix())) for path, _ in pairs]


def _with_format_suffix(rel: PurePosixPath, fmt: str) -> PurePosixPath:
    """``rel`` with its suffix replaced by the output format's (``walk.bvh`` -> ``walk_motion.npz``)."""
    from wbr.io.writers import FORMAT_SUFFIXES

    return rel.with_name(rel.stem + FORMAT_SUFFIXES[fmt])


def output_rel(clip: InputClip, robot: str, fmt: str) -> PurePosixPath:
    """The output's path relative to OUTDIR: ``<robot>/<rel with the format's suffix>``."""
    return PurePosixPath(robot) / _with_format_suffix(clip.rel, fmt)


def check_unique_outputs(clips: Iterable[InputClip], fmt: str) -> None:
    """Raise when two clips would write the same output (``walk.bvh`` and ``walk.npz`` side by side).

    Raises:
        BatchInputError: naming both inputs.
    """
    owners: dict[PurePosixPath, InputClip] = {}
    for clip in clips:
        key = _with_format_suffix(clip.rel, fmt)
        other = owners.setdefault(key, clip)
        if other is not clip:
            raise BatchInputError(
                f"{other.path} and {clip.path} would both write {key}: give only one of them"
            )
