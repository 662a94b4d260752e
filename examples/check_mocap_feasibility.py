"""Retarget every BVH of a mocap directory to TALOS and G1 and print the feasibility metrics.

    python examples/check_mocap_feasibility.py "$WBR_MOCAP_DIR/cmu" [--seconds 10] [--robots talos,g1]
        [--fps 30] [--jobs 2] [--max-rate 30] [--noise 0.01] [--balance zmp]

DIRECTORY defaults to ``$WBR_MOCAP_DIR/cmu``. Each clip is resampled to about ``--fps`` frames per second (0: its own rate) and cut to its first
``--seconds``; the table lists, per clip and robot, the metrics of the main job's targets (limits,
velocity, ground, slip, self-collision), the frames on which a hard constraint had to be relaxed and
the solve rate; the last lines count, per target, the runs that meet it. A target whose metric is NaN
does not apply to the run (slip, when no foot ever touches the ground): it is listed as 'n/a' and
counted as met, as ``sweep_refine.py`` skips it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from mocap_corpus import mocap_dir

KEYS = ("joint_limit_max_rad", "velocity_max_ratio", "penetration_max_m", "slip_mean_m_s", "slip_frac", "self_collision_max_m", "balance_frac", "tracking_mm", "zmp_frac", "root_speed_max_m_s")
LIMITS = {"joint_limit_max_rad": 1e-3, "velocity_max_ratio": 1.0, "penetration_max_m": 0.005, "slip_mean_m_s": 0.02, "slip_frac": 0.02, "self_collision_max_m": 0.002}


def meets(value: float, limit: float) -> bool:
    """Whether a metric meets its target; NaN (the target does not apply, e.g. slip on a clip
    where no foot ever touches) counts as met."""
    return math.isnan(value) or value <= limit


def cell(key: str, value: float) -> str:
    """A table cell: the value, or 'n/a' for a target that does not apply (NaN)."""
    return "n/a" if key in LIMITS and math.isnan(value) else f"{value:.4g}"


def add_noise(clip, noise: float, name: str):  # type: ignore[no-untyped-def]
    """The clip with white noise of ``noise`` m on every joint position (pose-estimation-like
    jitter), seeded by the file ``name`` so that every robot and script sees the same."""
    if noise <= 0:
        return clip
    import numpy as np

    rng = np.random.default_rng(zlib.crc32(name.encode()))
    return dataclasses.replace(clip, positions=clip.positions + rng.normal(scale=noise, size=clip.positions.shape))


def run_one(job: tuple[str, Path, float, float, float, float, str]) -> tuple[str, str, dict[str, float] | str, int, int, float]:
    """(robot, clip name, metrics or error, relaxed frames, frames, solve frames/s) of one run."""
    robot, path, seconds, fps, max_rate, noise, balance = job
    import numpy as np

    from wbr.errors import WbrError
    from wbr.io.load import load_clip
    from wbr.metrics import evaluate
    from wbr.pipeline import solve_clip
    from wbr.robot.model import load_robot

    try:
        clip = load_clip(path)
    except WbrError as exc:
        return robot, path.name, f"import failed: {exc}", 0, 0, 0.0
    step = max(1, int(round(clip.fps / fps))) if fps > 0 else 1
    n = int(seconds * clip.fps / step)
    clip = dataclasses.replace(clip, positions=clip.positions[::step][:n], fps=clip.fps / step)
    clip = add_noise(clip, noise, path.name)
    traj = solve_clip(clip, robot, "rotation-copy", balance=balance, refine="none", max_rate_hz=max_rate)
    m = evaluate(traj, load_robot(robot), clip)
    relaxed = len({r.frame for r in traj.relaxations})
    values = dict(m.values)
    # The floating base's fastest horizontal move (a lurch or a jump to the targets shows here).
    values["root_speed_max_m_s"] = float(np.max(np.linalg.norm(np.diff(traj.root_pos[:, :2], axis=0), axis=1), initial=0.0)) * traj.fps
    return robot, path.name, {k: values[k] for k in KEYS}, relaxed, traj.num_frames, traj.num_frames / max(traj.wall_time_s, 1e-9)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("directory", type=Path, nargs="?", default=None,
                        help="directory of clips, searched recursively (default: $WBR_MOCAP_DIR/cmu)")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--robots", default="talos,g1")
    parser.add_argument("--fps", type=float, default=30.0, help="resample to about this rate (0: the clip's own)")
    parser.add_argument("--jobs", type=int, default=1, help="clips solved in parallel")
    parser.add_argument("--glob", default="*.bvh")
    parser.add_argument("--noise", type=float, default=0.0, help="add white noise of this standard deviation (m) to every joint position")
    parser.add_argument("--balance", default="static", help="balance mode (static, zmp, centroidal, off)")
    parser.add_argument("--max-rate", type=float, default=0.0, help="solve at most this many frames/s, interpolate the rest (wbr solve --max-rate)")
    args = parser.parse_args()
    directory = mocap_dir(args.directory, "cmu")
    files = sorted(directory.rglob(args.glob))
    if not files:
        print(f"error: no {args.glob} files under {directory}", file=sys.stderr)
        return 2
    jobs = [(robot, f, args.seconds, args.fps, args.max_rate, args.noise, args.balance) for robot in args.robots.split(",") for f in files]
    print("robot | clip | " + " | ".join(KEYS) + " | relaxed frames | solve fps | meets targets")
    met = dict.fromkeys(LIMITS, 0)
    passed = total = 0
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for robot, name, m, relaxed, frames, rate in pool.map(run_one, jobs):
            if isinstance(m, str):
                print(f"{robot} | {name} | {m}")
                continue
            ok = all(meets(m[k], v) for k, v in LIMITS.items())
            for k, v in LIMITS.items():
                met[k] += meets(m[k], v)
            passed += ok
            total += 1
            print(f"{robot} | {name} | " + " | ".join(cell(k, m[k]) for k in KEYS) + f" | {relaxed}/{frames} | {rate:.0f} | {'yes' if ok else 'no'}", flush=True)
    print("runs meeting each target: " + ", ".join(f"{k} {v}/{total}" for k, v in met.items()))
    print(f"{passed}/{total} clip x robot runs meet every target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
