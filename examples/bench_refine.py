"""Benchmark the whole-clip refinement: seconds for a 10 s TALOS clip at 30 fps on one core
(sqp and nlp), and the peak memory of refining a 10-minute clip (measured in a subprocess).

    python examples/bench_refine.py                    # synthetic jittery 10 s clip, sqp + nlp, memory
    python examples/bench_refine.py --clip examples/clips/walk.npz --robot g1 --no-memory
    python examples/bench_refine.py --memory-only --minutes 10
    python examples/bench_refine.py --no-memory --methods sqp --config '{"self_collision.capsule_rows": "none"}'
    python examples/bench_refine.py --no-memory --methods sqp --repeat 5   # also min/median of 5 runs

``wbr bench`` times the refinement of real clips by phase (and this synthetic clip as one row);
this script adds nlp, jerk and tracking before and after, and the peak memory of a long clip.
The synthetic per-frame solution is ``wbr.refine.synthetic.synthetic_clip`` (smooth upper-body
motion and a foot lift, plus 0.01 rad white jitter); ``--clip`` runs the real per-frame solver on a
clip first (its time is not counted). BLAS/OpenMP are pinned to one thread before numpy loads.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def _jerk(dof: np.ndarray, fps: float) -> float:
    return float(np.mean(np.abs(np.diff(dof, n=3, axis=0))) * fps**3)


def _per_frame(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """(trajectory, targets, contacts) of the per-frame stage."""
    from wbr.robot.model import load_robot

    robot = load_robot(args.robot)
    if args.clip is None:
        from wbr.refine.synthetic import synthetic_clip

        return robot, *synthetic_clip(robot, seconds=args.seconds, fps=30.0, noise_rad=0.01, seed=0)
    from wbr.io.load import load_clip
    from wbr.pipeline import solve_clip
    from wbr.skeleton import CANONICAL_JOINTS
    from wbr.types import Contacts, Targets

    # The per-frame trajectory carries the targets it was solved for and the contacts it enforced.
    traj = solve_clip(load_clip(args.clip), args.robot, refine="none")
    weights = np.array([robot.problem.keypoint(k).weight for k in CANONICAL_JOINTS])
    targets = Targets(traj.targets, CANONICAL_JOINTS, weights, traj.fps, traj.prior)
    contacts = Contacts(traj.contacts[:, 0].copy(), traj.contacts[:, 1].copy())
    return robot, traj, targets, contacts


def bench_speed(args: argparse.Namespace) -> dict[str, object]:
    """Seconds of each method on one clip, with jerk and tracking before and after."""
    from wbr.refine import RefineConfig, refine

    config = RefineConfig().with_overrides(json.loads(args.config)) if args.config else None

    robot, traj, targets, contacts = _per_frame(args)
    out: dict[str, object] = {"robot": args.robot, "frames": traj.num_frames, "fps": traj.fps}
    track0 = float(np.mean(np.linalg.norm(traj.keypoints - targets.positions, axis=-1)) * 1000)
    out["none"] = {"jerk_rad_s3": _jerk(traj.dof_pos, traj.fps), "tracking_mm": track0}
    for method in args.methods:
        walls, cpus = [], []
        for _ in range(max(args.repeat, 1)):
            t0, c0 = time.perf_counter(), time.process_time()
            res = refine(traj, robot, targets, contacts, method, config)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        # The first run (imports, caches) is what a one-off refinement costs; with --repeat the
        # least and the median of all runs too (a shared machine's noise only adds time).
        seconds, cpu = walls[0], cpus[0]
        out[method] = {
            "seconds": round(seconds, 3),
            "cpu_seconds": round(cpu, 3),
            **({"min_seconds": round(min(walls), 3), "median_seconds": round(float(np.median(walls)), 3)}
               if len(walls) > 1 else {}),
            "jerk_rad_s3": _jerk(res.dof_pos, res.fps),
            "tracking_mm": float(np.mean(np.linalg.norm(res.keypoints - targets.positions, axis=-1)) * 1000),
        }
    return out


def memory_child(minutes: float, robot_name: str) -> dict[str, object]:
    """Refine a synthetic clip of ``minutes`` (30 fps) with sqp; peak RSS before and after (MiB)."""
    from wbr.refine import refine
    from wbr.refine.synthetic import synthetic_clip
    from wbr.robot.model import load_robot

    robot = load_robot(robot_name)
    traj, targets, contacts = synthetic_clip(robot, seconds=60.0 * minutes, fps=30.0, noise_rad=0.01, seed=0)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t0, c0 = time.perf_counter(), time.process_time()
    res = refine(traj, robot, targets, contacts, "sqp")
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "robot": robot_name,
        "frames": traj.num_frames,
        "seconds": round(seconds, 1),
        "cpu_seconds": round(cpu, 1),
        "peak_rss_before_refine_mib": round(before, 1),
        "peak_rss_mib": round(peak, 1),
        "jerk_before": _jerk(traj.dof_pos, 30.0),
        "jerk_after": _jerk(res.dof_pos, 30.0),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="talos")
    parser.add_argument("--clip", default=None, help="clip to solve per frame first (default: synthetic)")
    parser.add_argument("--seconds", type=float, default=10.0, help="synthetic clip length (s)")
    parser.add_argument("--methods", nargs="+", default=["sqp", "nlp"])
    parser.add_argument("--minutes", type=float, default=10.0, help="clip length of the memory test")
    parser.add_argument("--config", default=None, help="RefineConfig overrides as JSON (speed runs)")
    parser.add_argument("--repeat", type=int, default=1, help="speed runs of each method (min and median)")
    parser.add_argument("--no-memory", action="store_true")
    parser.add_argument("--memory-only", action="store_true")
    parser.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        print(json.dumps(memory_child(args.minutes, args.robot)))
        return
    if not args.memory_only:
        print(json.dumps(bench_speed(args), indent=1))
    if not args.no_memory:
        cmd = [sys.executable, __file__, "--memory-child", "--minutes", str(args.minutes)]
        cmd += ["--robot", args.robot]
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        print(done.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
