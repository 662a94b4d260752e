"""Convert the shipped example clips from the CMU BVH files to canonical clip npz files.

    python examples/convert_cmu_clips.py [--cmu-dir DIR] [--out examples/clips]

``--cmu-dir`` defaults to ``$WBR_MOCAP_DIR/cmu``.

Each clip is a window of a CMU file (after the calibration T-pose is dropped), downsampled from
120 to 30 fps by keeping every 4th frame (the leap stays at the recorded 120 fps), mapped to the canonical skeleton (wbr.io.load) and
re-grounded on its own frames. Sources and frame ranges are written to examples/clips/NOTICE.md
(kept by hand) and into each file's ``source`` field.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

from mocap_corpus import mocap_dir

from wbr.io.canonical import to_canonical
from wbr.io.clip_npz import save_clip_npz
from wbr.io.load import import_clip
from wbr.io.presets import CMU_ACKNOWLEDGEMENT


@dataclass(frozen=True)
class ClipSpec:
    """One example clip: CMU file, window in recorded frames (after the T-pose), output name."""

    name: str
    file: str
    description: str
    start: int  # first recorded frame (0 = first frame after the dropped T-pose)
    stop: int  # one past the last recorded frame, at the file's 120 fps
    step: int = 4  # 120 fps -> 30 fps


CLIPS = (
    ClipSpec("walk", "06_01.bvh", "walk, straight, ~1.0 m/s", 0, 492),
    ClipSpec("gesture", "02_07.bvh", "swordplay, arms moving fast, feet nearly still", 1420, 2020),
    ClipSpec("dance", "05_02.bvh", "modern dance, expressive arms and a pirouette", 380, 980),
    ClipSpec("leap", "49_04.bvh", "run and leap, with a flight phase; kept at 120 fps", 0, 251, step=1),
)


def convert(spec: ClipSpec, cmu_dir: Path, out_dir: Path) -> Path:
    """Write ``out_dir/<name>.npz`` for one spec; return its path."""
    report = import_clip(cmu_dir / spec.file)
    full = report.clip
    window = full.positions[spec.start : spec.stop : spec.step]
    first_line = spec.start + report.dropped_frames
    last_line = spec.stop - 1 + report.dropped_frames
    every = f"every {spec.step}th frame" if spec.step > 1 else "every frame"
    source = (
        f"CMU mocap {spec.file} ({spec.description}), MOTION frames {first_line}-{last_line} "
        f"(0-based, T-pose frame 0 dropped), {every}: {full.fps / spec.step:g} fps; "
        f"{CMU_ACKNOWLEDGEMENT}"
    )
    clip = replace(full, positions=window, fps=full.fps / spec.step, source=source)
    clip = to_canonical(clip, "canonical")  # re-ground on the window's own frames
    path = out_dir / f"{spec.name}.npz"
    save_clip_npz(clip, path)
    print(f"{path}: {clip.num_frames} frames, {clip.fps:g} fps, {clip.duration_s:.2f} s, from {spec.file}")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu-dir", type=Path, default=None, help="CMU BVH directory (default: $WBR_MOCAP_DIR/cmu)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "clips")
    parser.add_argument("--only", nargs="*", default=None, help="convert only these clip names")
    args = parser.parse_args()
    cmu_dir = mocap_dir(args.cmu_dir, "cmu")
    for spec in CLIPS:
        if args.only is None or spec.name in args.only:
            convert(spec, cmu_dir, args.out)


if __name__ == "__main__":
    main()
