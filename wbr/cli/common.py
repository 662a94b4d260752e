"""Options and helpers shared by the CLI commands."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from wbr.types import HumanClip


def clip_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Importer options for commands that read a human clip (BVH or npz)."""
    f = click.option("--skeleton", default=None, help="Skeleton preset (default: detected from joint names).")(f)
    f = click.option("--units", default=None, help="BVH length unit: auto, m, cm, cmu, inch or a scale factor.")(f)
    f = click.option("--fps", "clip_fps", type=float, default=None, help="Override the clip's frame rate.")(f)
    f = click.option("--keep-tpose", is_flag=True, help="Keep a BVH calibration T-pose in frame 0.")(f)
    f = click.option(
        "--resample",
        type=float,
        default=None,
        help="Resample the clip to this frame rate before solving (e.g. 30 for 120 fps mocap).",
    )(f)
    return f


def load_clip_from_options(path: Path, kw: dict[str, Any]) -> HumanClip:
    """Load a canonical clip with the importer options of ``clip_options``."""
    from wbr.io.load import load_clip
    from wbr.io.resample import resample_clip

    clip = load_clip(
        path,
        skeleton=kw.get("skeleton"),
        units=kw.get("units"),
        fps=kw.get("clip_fps"),
        keep_tpose=bool(kw.get("keep_tpose", False)),
    )
    rate = kw.get("resample")
    return clip if rate is None else resample_clip(clip, float(rate))


@contextlib.contextmanager
def progress_bar(total: int, desc: str, disable: bool = False) -> Iterator[Any]:
    """A tqdm progress bar on stderr (``update(n)``), or a no-op when disabled."""
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="frame", disable=disable, leave=False) as bar:
        yield bar
