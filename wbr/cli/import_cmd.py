"""``wbr import``: read a BVH / npz clip, map it to the canonical skeleton, write a clip npz."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from wbr.cli.common import importer_arguments, importer_options
from wbr.errors import ClipFormatError
from wbr.io.clip_npz import save_clip_npz
from wbr.io.load import import_clip


@click.command("import")
@click.argument("motion", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Canonical clip .npz to write.",
)
@importer_options
def import_cmd(
    motion: Path,
    output: Path,
    **importer_kw: Any,
) -> None:
    """Import MOTION as a canonical clip: 18 joints, metres, z up, feet on z = 0.

    MOTION is a .bvh, a clip .npz, an AMASS/SMPL parameter .npz (needs --body-model or
    $WBR_BODY_MODELS), or a keypoint .npz/.npy (SMPL-24, COCO-17, Human3.6M-17).

    Prints one summary line: frames, fps, joints, body height (vertical joint extent) and head
    joint height, preset, units.
    """
    if output.suffix.lower() != ".npz":
        raise ClipFormatError(f"{output}: output must be a .npz file, found suffix '{output.suffix}'")
    report = import_clip(motion, **importer_arguments(importer_kw))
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
