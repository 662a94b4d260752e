"""Retarget every BVH of a mocap directory to TALOS and G1 and print the feasibility metrics.

    python examples/check_mocap_feasibility.py ../shared/data/mocap/cmu [--seconds 10] [--robots talos,g1]

Each clip is resampled to about 30 fps and cut to its first ``--seconds``; the table lists, per clip
and robot, the metrics of the main job's targets (limits, velocity, ground, slip, self-collision)
and the number of frames on which a hard constraint had to be relaxed.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from wbr.errors import WbrError
from wbr.io.load import load_clip
from wbr.metrics import evaluate
from wbr.pipeline import solve_clip
from wbr.robot.model import load_robot

KEYS = ("joint_limit_max_rad", "velocity_max_ratio", "penetration_max_m", "slip_mean_m_s", "slip_frac", "self_collision_max_m", "balance_frac", "tracking_mm")
LIMITS = {"joint_limit_max_rad": 1e-3, "velocity_max_ratio": 1.0, "penetration_max_m": 0.005, "slip_mean_m_s": 0.02, "slip_frac": 0.02, "self_collision_max_m": 0.002}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("directory", type=Path)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--robots", default="talos,g1")
    args = parser.parse_args()
    files = sorted(args.directory.glob("*.bvh"))
    print("robot | clip | " + " | ".join(KEYS) + " | relaxed frames | meets targets")
    passed = total = 0
    for robot in args.robots.split(","):
        model = load_robot(robot)
        for f in files:
            try:
                clip = load_clip(f)
            except WbrError as exc:
                print(f"{robot} | {f.name} | import failed: {exc}")
                continue
            step = max(1, int(round(clip.fps / 30.0)))
            n = int(args.seconds * clip.fps / step)
            clip = dataclasses.replace(clip, positions=clip.positions[::step][:n], fps=clip.fps / step)
            traj = solve_clip(clip, robot, "rotation-copy")
            m = evaluate(traj, model, clip)
            ok = all(m[k] <= v for k, v in LIMITS.items())
            passed += ok
            total += 1
            relaxed = len({r.frame for r in traj.relaxations})
            print(f"{robot} | {f.name} | " + " | ".join(f"{m[k]:.4g}" for k in KEYS) + f" | {relaxed}/{traj.num_frames} | {'yes' if ok else 'no'}", flush=True)
    print(f"{passed}/{total} clip x robot runs meet every target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
