"""Options and helpers shared by the CLI commands."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from wbr.types import HumanClip


def input_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Importer options for AMASS/SMPL parameter files and keypoint files (wbr.io.load.InputOptions)."""
    f = click.option(
        "--body-model",
        "body_model",
        default=None,
        type=click.Path(file_okay=False, path_type=str),
        help="Body-model directory for AMASS/SMPL files (smplx layout: DIR/smplh/SMPLH_MALE.npz, "
        "DIR/smplx/SMPLX_NEUTRAL.npz ...); default $WBR_BODY_MODELS.",
    )(f)
    f = click.option(
        "--gender",
        type=click.Choice(["neutral", "male", "female"]),
        default=None,
        help="Body model gender (default: the AMASS file's).",
    )(f)
    f = click.option(
        "--up",
        "up_axis",
        type=click.Choice(["z", "y", "y-down"]),
        default=None,
        help="Axis convention of an AMASS/SMPL or keypoint file: z (z up: AMASS, Human3.6M world), "
        "y (y up, OpenGL), y-down (camera: x right, y down, z forward). Default: z for AMASS/SMPL, "
        "y-down for COCO-17 and Human3.6M-17 keypoints.",
    )(f)
    f = click.option(
        "--min-confidence",
        "min_confidence",
        type=click.FloatRange(min=0.0),
        default=0.3,
        show_default=True,
        help="Keypoint samples with a lower confidence are filled over time (linear between confident frames).",
    )(f)
    return f


def input_options_from(kw: dict[str, Any]) -> Any:
    """The ``InputOptions`` of the ``input_options`` values in ``kw``."""
    from wbr.io.load import InputOptions

    return InputOptions(
        body_model=kw.get("body_model"),
        gender=kw.get("gender"),
        up=kw.get("up_axis"),
        min_confidence=float(kw.get("min_confidence", 0.3)),
    )


def clip_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Importer options for commands that read a human clip (BVH, npz, AMASS/SMPL, keypoints)."""
    f = input_options(f)
    f = click.option(
        "--skeleton",
        default=None,
        help="Skeleton preset or keypoint layout (smpl24, smpl22, coco17, h36m17); default: detected from "
        "joint names / joint count.",
    )(f)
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
        inputs=input_options_from(kw),
    )
    rate = kw.get("resample")
    return clip if rate is None else resample_clip(clip, float(rate))


@contextlib.contextmanager
def progress_bar(total: int, desc: str, disable: bool = False) -> Iterator[Any]:
    """A tqdm progress bar on stderr (``update(n)``), or a no-op when disabled."""
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="frame", disable=disable, leave=False) as bar:
        yield bar
