"""Sweep the whole-clip refinement over clips and robots: per-frame (``none``) against ``sqp``/``nlp``.

    python examples/sweep_refine.py                        # shipped clips + a CMU/Bandai selection
    python examples/sweep_refine.py --clips examples/clips/walk.npz --robots talos --methods sqp nlp
    python examples/sweep_refine.py --cache /tmp/wbr_sweep  # reuse per-frame solutions between runs
    python examples/sweep_refine.py --fps 0 --seconds 3 --clips "$WBR_MOCAP_DIR/cmu/02_01.bvh"

The default selection (no ``--clips``) reads its CMU and Bandai clips from ``$WBR_MOCAP_DIR``.

Each clip is resampled to about 30 fps (``--fps``; 0: kept at its own rate, 120 fps for CMU) and
cut to its first ``--seconds``; it is solved
per frame once (rotation-copy prior, static balance or ``--balance``), then refined with each method. Every row is
judged by ``wbr.metrics.evaluate`` (the numbers ``wbr eval`` prints) against the issue's targets:
joint limits within 1e-3 rad, velocity ≤ the URDF limit, ground penetration ≤ 5 mm, foot slip
mean < 0.02 m/s and < 2 % of touching frames above 0.1 m/s, self-collision ≤ 2 mm, balance no
worse than per-frame; and, against the per-frame row of the same clip and robot, jerk at most half
and tracking at most 10 % worse. A hard target the per-frame solution already misses counts as
kept when the refinement is no worse than per-frame on it (within ``NO_WORSE``). Seconds are CPU
seconds of the refinement alone (BLAS pinned to one thread); on the ``none`` rows, the per-frame
solver's own ``wall_time_s``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pickle  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from wbr.metrics.targets import HARD_TARGETS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SHIPPED_CLIPS = ("examples/clips/walk.npz", "examples/clips/gesture.npz", "examples/clips/dance.npz")
#: The rest of the default selection, relative to the mocap corpus ($WBR_MOCAP_DIR).
CORPUS_CLIPS = (
    "cmu/02_02.bvh",
    "cmu/07_12.bvh",
    "cmu/16_21.bvh",
    "cmu/05_02.bvh",
    "cmu/02_05.bvh",
    "bandai-namco-1/dataset-1_walk_normal_001.bvh",
    "bandai-namco-1/dataset-1_bow_normal_001.bvh",
)

#: Hard targets: metric -> absolute bound, ``wbr.metrics.targets`` (a refinement may also keep
#: per-frame's value where per-frame already misses the bound).
HARD = HARD_TARGETS
#: "No worse than per-frame" allows this much (metres: 0.1 mm; slip: 1 mm/s; fractions exact).
NO_WORSE = {
    "penetration_max_m": 1e-4,
    "self_collision_max_m": 1e-4,
    "slip_mean_m_s": 1e-3,
    "joint_limit_max_rad": 1e-6,
}
COLUMNS = (
    "joint_limit_max_rad", "velocity_max_ratio", "penetration_max_m", "slip_mean_m_s", "slip_frac",
    "self_collision_max_m", "balance_frac", "jerk_mean_rad_s3", "tracking_mm",
)


def _per_frame(  # type: ignore[no-untyped-def]
    path: str, robot: str, fps: float, seconds: float, cache: Path | None, balance: str = "static", noise: float = 0.0
):
    """(human clip, per-frame trajectory, targets, contacts), cached on disk when ``cache`` is set."""
    from wbr.io.load import load_clip
    from wbr.io.resample import resample_clip
    from wbr.pipeline import get_solver, prepare
    from wbr.robot.model import load_robot
    from wbr.solve.config import SolverConfig

    key = hashlib.sha1(f"{Path(path).resolve()}|{robot}|{fps}|{seconds}|{balance}|{noise}".encode()).hexdigest()[:16]
    file = None if cache is None else cache / f"{Path(path).stem}_{robot}_{key}.pkl"
    if file is not None and file.exists():
        with open(file, "rb") as fh:
            return pickle.load(fh)
    clip = load_clip(path)
    if fps > 0 and abs(clip.fps - fps) > 1.0:
        clip = resample_clip(clip, fps)
    n = min(clip.num_frames, int(round(seconds * clip.fps)))
    clip = dataclasses.replace(clip, positions=clip.positions[:n])
    if noise > 0:
        from check_mocap_feasibility import add_noise  # the same jitter as the per-frame sweep's

        clip = add_noise(clip, noise, Path(path).name)
    model = load_robot(robot)
    human, contacts, targets = prepare(clip, model)
    traj = get_solver(robot, SolverConfig(balance=balance)).solve(targets, contacts)
    out = (human, traj, targets, contacts)
    if file is not None:
        file.parent.mkdir(parents=True, exist_ok=True)
        with open(file, "wb") as fh:
            pickle.dump(out, fh)
    return out


def _verdict(m: dict[str, float], base: dict[str, float]) -> list[str]:
    """Names of the targets row ``m`` misses (against the per-frame row ``base``)."""
    miss = []
    for k, bound in HARD.items():
        v, b = m[k], base[k]
        if math.isnan(v):
            continue
        if v > bound and not v <= b + NO_WORSE.get(k, 1e-9):
            miss.append(k)
    if not math.isnan(m["balance_frac"]) and m["balance_frac"] > base["balance_frac"] + 1e-9:
        miss.append("balance_frac")
    if m["jerk_mean_rad_s3"] > 0.5 * base["jerk_mean_rad_s3"]:
        miss.append("jerk")
    if m["tracking_mm"] > 1.1 * base["tracking_mm"]:
        miss.append("tracking")
    return miss


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", nargs="+", default=None,
                        help="clip files (default: the shipped clips and a CMU/Bandai selection from $WBR_MOCAP_DIR)")
    parser.add_argument("--robots", nargs="+", default=["talos", "g1"])
    parser.add_argument("--methods", nargs="+", default=["sqp"])
    parser.add_argument("--fps", type=float, default=30.0, help="resample to this rate (0: the clip's own)")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--cache", type=Path, default=None, help="directory caching the per-frame solutions")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    parser.add_argument("--config", default=None, help="RefineConfig overrides as JSON")
    parser.add_argument("--noise", type=float, default=0.0, help="add white noise of this standard deviation (m) "
                        "to every joint position (as check_mocap_feasibility.py --noise)")
    parser.add_argument("--balance", default="static", help="per-frame balance mode (static, zmp, off); "
                        "zmp refines with the CoM held on the per-frame one, as wbr solve does")
    args = parser.parse_args()
    if args.clips is None:
        from mocap_corpus import mocap_dir

        corpus = mocap_dir()
        args.clips = [*SHIPPED_CLIPS, *(str(corpus / c) for c in CORPUS_CLIPS)]

    import logging

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from wbr.metrics import evaluate
    from wbr.refine import RefineConfig, refine
    from wbr.robot.model import load_robot

    overrides = json.loads(args.config) if args.config else {}
    if args.balance == "zmp":
        from wbr.pipeline import ZMP_REFINE_BOX_M

        overrides.setdefault("balance.com_box_m", ZMP_REFINE_BOX_M)
    config = RefineConfig().with_overrides(overrides) if overrides else None

    rows: list[dict[str, object]] = []
    head = " | ".join(COLUMNS)
    print(f"| clip | robot | method | frames | fps | cpu s | {head} | jerk ratio | tracking ratio | misses |")
    print("|" + "---|" * (len(COLUMNS) + 9))
    for robot in args.robots:
        model = load_robot(robot)
        for path in args.clips:
            if not Path(path).exists():
                print(f"| {Path(path).name} | {robot} | missing | | | | " + " | " * len(COLUMNS) + "| | |")
                continue
            human, traj, targets, contacts = _per_frame(path, robot, args.fps, args.seconds, args.cache, args.balance, args.noise)
            base = dict(evaluate(traj, model, human).values)
            results = [("none", traj, float(traj.wall_time_s))]
            for method in args.methods:
                c0 = time.process_time()
                out = refine(traj, model, targets, contacts, method, config)
                results.append((method, out, time.process_time() - c0))
            for method, tr, cpu in results:
                m = dict(evaluate(tr, model, human).values)
                jr = m["jerk_mean_rad_s3"] / base["jerk_mean_rad_s3"]
                tr_ratio = m["tracking_mm"] / base["tracking_mm"]
                miss = [] if method == "none" else _verdict(m, base)
                row = {
                    "clip": Path(path).name, "robot": robot, "method": method, "frames": tr.num_frames,
                    "fps": tr.fps,
                    "cpu_s": cpu, **{k: m[k] for k in COLUMNS}, "jerk_ratio": jr, "tracking_ratio": tr_ratio,
                    "misses": miss,
                }
                verdict = ",".join(miss) if miss else ("ok" if method != "none" else "")
                rows.append(row)
                print(f"| {row['clip']} | {robot} | {method} | {tr.num_frames} | {tr.fps:g} | {cpu:.2f} | "
                      + " | ".join(f"{m[k]:.4g}" for k in COLUMNS)
                      + f" | {jr:.3f} | {tr_ratio:.3f} | {verdict} |",
                      flush=True)
    refined = [r for r in rows if r["method"] != "none"]
    ok = sum(1 for r in refined if not r["misses"])
    print(f"\n{ok}/{len(refined)} refined runs meet every target")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
