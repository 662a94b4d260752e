"""``wbr import``: read a BVH / npz clip, map it to the canonical skeleton, write a clip npz."""

from __future__ import annotations

from pathlib import Path

import click

from wbr.cli.common import input_options, input_options_from
from wbr.errors import ClipFormatError
from wbr.io.bvh import UNIT_SCALES
from wbr.io.clip_npz import save_clip_npz
from wbr.io.keypoints import LAYOUT_NAMES
from wbr.io.load import import_clip
from wbr.io.presets import PRESET_NAMES

_UNITS_HELP = (
    "Length unit of the file: auto (detected from the body height), "
    + ", ".join(f"{name} ({scale:g} m)" for name, scale in UNIT_SCALES.items())
    + ", or metres per file unit as a number. cmu is the CMU ASF unit; daz-scaled the DAZ figure / 128."
)


def _parse_units(value: str) -> str | float:
    try:
        return float(value)
    except ValueError:
        return value


@click.command("import")
@click.argument("motion", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Canonical clip .npz to write.",
)
@click.option(
    "--skeleton",
    type=click.Choice(PRESET_NAMES + LAYOUT_NAMES, case_sensitive=False),
    default=None,
    help="Skeleton preset of the input, or keypoint layout of a keypoint file; detected from the "
    "joint names (joint count for keypoints) when omitted.",
)
@click.option("--units", default="auto", show_default=True, help=_UNITS_HELP)
@click.option(
    "--fps",
    type=float,
    default=None,
    help="Frame rate override (headers can be wrong: CMU 60_10/61_10 say 120, were captured at 60).",
)
@click.option(
    "--keep-tpose",
    is_flag=True,
    help="Keep the leading calibration frame(s): CMU T-pose, 07_12 zero frame, DAZ root-reset frame.",
)
@input_options
def import_cmd(
    motion: Path,
    output: Path,
    skeleton: str | None,
    units: str,
    fps: float | None,
    keep_tpose: bool,
    **input_kw: object,
) -> None:
    """Import MOTION as a canonical clip: 18 joints, metres, z up, feet on z = 0.

    MOTION is a .bvh, a clip .npz, an AMASS/SMPL parameter .npz (needs --body-model or
    $WBR_BODY_MODELS), or a keypoint .npz/.npy (SMPL-24, COCO-17, Human3.6M-17).

    Prints one summary line: frames, fps, joints, body height (vertical joint extent) and head
    joint height, preset, units.
    """
    if output.suffix.lower() != ".npz":
        raise ClipFormatError(f"{output}: output must be a .npz file, found suffix '{output.suffix}'")
    report = import_clip(
        motion, skeleton=skeleton, units=_parse_units(units), fps=fps, keep_tpose=keep_tpose,
        inputs=input_options_from(dict(input_kw)),
    )
    save_clip_npz(report.clip, output)
    clip = report.clip
    dropped = f", dropped {report.dropped_frames} calibration frame(s)" if report.dropped_frames else ""
    click.echo(
        f"{output}: {clip.num_frames} frames at {clip.fps:g} fps ({clip.duration_s:.2f} s), "
        f"{len(clip.joint_names)} joints, height {report.body_height_m:.2f} m "
        f"(head joint {report.height_m:.2f} m), "
        f"preset {report.preset}, units {report.units}{dropped}"
    )


COMMANDS = [import_cmd]
