"""Sweep the balance modes over a mocap directory: dynamics, fidelity and the hard targets, per clip.

    python examples/sweep_dynamics.py "$WBR_MOCAP_DIR/cmu" [--modes static,zmp,centroidal]
        [--robots talos,g1] [--fps 30] [--seconds 10] [--every 1] [--jobs 1] [--json out.json]

DIRECTORY defaults to ``$WBR_MOCAP_DIR/cmu``. Each BVH (every ``--every``-th) is resampled to about
``--fps`` (0: its own rate), cut to its first ``--seconds``, and solved as ``wbr solve`` does
(rotation-copy prior, sqp refinement) in each balance mode; every row is judged by
``wbr.metrics.evaluate``, the numbers ``wbr eval`` prints. The last lines give, per robot and
mode, the median and worst dynamically consistent fraction, the runs meeting every kinematic
hard target, and the medians of tracking error, bone-direction cosine and solve time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from mocap_corpus import mocap_dir

from wbr.metrics.targets import HARD_TARGETS, hard_target_misses

KEYS = ("dyn_consistent_frac", "root_speed_max_m_s", "com_acc_max_g", "torque_over_frac", "tracking_mm", "bone_cosine",
        *HARD_TARGETS)


def run_one(job: tuple[str, str, Path, float, float]) -> dict[str, object]:
    """One (robot, mode, clip) row: the metrics of ``KEYS``, the seconds, the human pelvis's top speed."""
    robot, mode, path, seconds, fps = job
    from wbr.io.load import load_clip
    from wbr.metrics import evaluate
    from wbr.pipeline import canonical, solve_clip
    from wbr.robot.model import load_robot

    clip = load_clip(path)
    step = max(1, round(clip.fps / fps)) if fps > 0 else 1
    n = int(seconds * clip.fps / step)
    clip = dataclasses.replace(clip, positions=clip.positions[::step][:n], fps=clip.fps / step)
    model = load_robot(robot)
    t0 = time.perf_counter()
    traj = solve_clip(clip, model, balance=mode)
    wall = time.perf_counter() - t0
    human = canonical(clip)
    values = evaluate(traj, model, human).values
    pelvis = human.positions[:, 0, :2]
    speed = np.linalg.norm(pelvis[2:] - pelvis[:-2], axis=1) * human.fps / 2.0
    row: dict[str, object] = {"robot": robot, "mode": mode, "clip": path.name, "seconds": wall,
                              "pelvis_max_m_s": float(speed.max(initial=0.0))}
    row.update({k: float(values.get(k, float("nan"))) for k in KEYS})
    row["hard_ok"] = not hard_target_misses(values)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory", type=Path, nargs="?", default=None)
    parser.add_argument("--modes", default="static,zmp,centroidal")
    parser.add_argument("--robots", default="talos,g1")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--every", type=int, default=1, help="every k-th clip")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    clips = sorted(mocap_dir(args.directory, "cmu").glob("*.bvh"))[:: args.every]
    jobs = [(r, m, c, args.seconds, args.fps) for c in clips for r in args.robots.split(",") for m in args.modes.split(",")]
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(run_one, jobs):
            rows.append(row)
            print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    print()
    print("| robot | mode | runs | consistent median (worst) | hard targets met | root − pelvis max m/s | tracking mm | bone cosine | s per clip |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in args.robots.split(","):
        for m in args.modes.split(","):
            sel = [x for x in rows if x["robot"] == r and x["mode"] == m]
            if not sel:
                continue
            col = {k: np.array([float(x[k]) for x in sel]) for k in (*KEYS, "seconds", "pelvis_max_m_s")}  # type: ignore[arg-type]
            over = col["root_speed_max_m_s"] - col["pelvis_max_m_s"]
            print(f"| {r} | {m} | {len(sel)} | {np.median(col['dyn_consistent_frac']):.0%} ({col['dyn_consistent_frac'].min():.0%}) "
                  f"| {sum(bool(x['hard_ok']) for x in sel)}/{len(sel)} | {np.median(over):+.2f} (max {over.max():+.2f}) "
                  f"| {np.median(col['tracking_mm']):.1f} | {np.nanmedian(col['bone_cosine']):.3f} | {np.median(col['seconds']):.1f} |")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
