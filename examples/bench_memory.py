"""Peak memory and speed of the whole default path on a long clip.

    python examples/bench_memory.py                                   # shipped walk, 10 minutes, TALOS and G1
    python examples/bench_memory.py "$WBR_MOCAP_DIR/cmu/16_21.bvh" --minutes 10 --robots g1

The clip (BVH or npz, resampled to ``--fps``) is played forward and backward in turn until it
lasts ``--minutes``: real motion, continuous at every turn (the velocity reverses), so no seam
teleports the body. Each robot runs in a fresh Python process, one core, that solves it with
``wbr.pipeline.solve_clip`` and the defaults (what ``wbr solve`` runs: the prior, both per-frame
passes and the centroidal plan, the refinement, the hard-target check) and reports its peak
resident memory (``wbr.batch.task.peak_rss_mb``: the whole process, interpreter, libraries and robot
included), the wall time of each stage and the frames per second. Writes a JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = """
import json, sys, time, dataclasses
import numpy as np
from wbr.batch.task import peak_rss_mb
from wbr.bench.threads import one_thread
from pathlib import Path
from wbr.bench.clips import load_bench_clip
from wbr.pipeline import solve_clip
from wbr.robot.model import load_robot
from wbr.metrics.targets import hard_target_misses, hard_target_values

path, robot_name, fps, minutes = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
clip = load_bench_clip(Path(path).name, Path(path), fps).clip  # read as `wbr bench` reads it
p = np.asarray(clip.positions)
n = int(round(minutes * 60.0 * clip.fps))
passes, k = [], 0
while sum(len(x) for x in passes) < n:
    passes.append(p if k % 2 == 0 else p[::-1][1:])
    k += 1
long_clip = dataclasses.replace(clip, positions=np.concatenate(passes)[:n])
robot = load_robot(robot_name)
stages = {}
with one_thread():
    t0 = time.perf_counter()
    traj = solve_clip(long_clip, robot, on_stage=lambda name, s: stages.__setitem__(name, s))
    wall = time.perf_counter() - t0
misses = hard_target_misses(hard_target_values(traj, robot))
peak_mib = peak_rss_mb()
print(json.dumps({"robot": robot_name, "frames": n, "fps": clip.fps, "seconds_of_motion": n / clip.fps,
                  "wall_s": wall, "frames_per_s": n / wall, "stages_s": stages,
                  "peak_rss_mib": peak_mib, "hard_targets_missed": misses}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clip", nargs="?", default=str(ROOT / "examples" / "clips" / "walk.npz"))
    ap.add_argument("--robots", default="talos,g1")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0, help="rate BVH clips are resampled to (npz clips keep theirs)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if not Path(args.clip).is_file():
        raise SystemExit(f"error: {args.clip}: no such clip file")
    if args.minutes <= 0:
        raise SystemExit(f"error: --minutes must be positive, found {args.minutes}")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    rows = []
    for robot in [r for r in args.robots.split(",") if r]:
        out = subprocess.run([sys.executable, "-c", CHILD, args.clip, robot, str(args.fps), str(args.minutes)],
                             env=env, capture_output=True, text=True, check=False)
        if out.returncode != 0:
            raise SystemExit(f"error: {robot}: the child failed (exit {out.returncode}):\n{out.stderr[-2000:]}")
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(row)
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in row["stages_s"].items())
        peak = "n/a" if row["peak_rss_mib"] is None else f"{row['peak_rss_mib']:.0f} MiB"
        print(f"{robot}: {row['frames']} frames ({row['seconds_of_motion'] / 60:.1f} min at {row['fps']:g} fps) in "
              f"{row['wall_s']:.1f} s = {row['frames_per_s']:.1f} frames/s ({stages}); peak RSS {peak}; "
              f"hard targets missed: {', '.join(row['hard_targets_missed']) or 'none'}", flush=True)
    if args.json is not None:
        from wbr.io.atomic import atomic_open

        with atomic_open(args.json, "w") as fh:
            json.dump({"clip": args.clip, "minutes": args.minutes, "runs": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
