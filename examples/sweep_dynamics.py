"""Sweep the balance modes over a mocap directory: dynamics, fidelity and the hard targets, per clip.

    python examples/sweep_dynamics.py ["$WBR_MOCAP_DIR/cmu" | CLIP ...] [--modes static,zmp,centroidal]
        [--robots talos,g1] [--fps 30] [--seconds 10] [--every 1] [--jobs 1] [--json out.json]
        [--variant NAME:KEY=VALUE,...]

Each path is a directory (its BVH files, every ``--every``-th) or a clip file (BVH or npz); none:
``$WBR_MOCAP_DIR/cmu``. Each clip is resampled to about ``--fps`` (0: its own rate), cut to its
first ``--seconds``, and solved as ``wbr solve`` does (rotation-copy prior, sqp refinement) in
each balance mode and each ``--variant`` (a name and ``CentroidalConfig`` overrides for the
centroidal plan or, prefixed ``refine.``, for every mode's refinement, ``feet.`` for the per-frame
solver's foot contacts, ``solver.`` for its other options, ``contacts.`` for the mode's contact detection, e.g. ``--variant base: --variant
ankle:torque_load_g=1.3 --variant torque:refine.terms.extra=joint_torque``; default: one variant,
no overrides); every row is judged by ``wbr.metrics.evaluate``, the numbers ``wbr eval``
prints. The last lines give, per robot, mode and variant, the median and worst dynamically
consistent fraction, the median and worst fraction of frames over a torque limit and the largest
torque ratio, the runs meeting every kinematic hard target, and the medians of tracking error,
bone-direction cosine and solve time (with the median ratio of solve times to the first variant
on the same clips, which a sweep on a shared machine needs: absolute times are contended).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from mocap_corpus import mocap_dir

from wbr.metrics.dynamics import CAUSE_METRICS
from wbr.metrics.targets import HARD_TARGETS, hard_target_misses

KEYS = ("dyn_consistent_frac", *CAUSE_METRICS, "root_speed_max_m_s", "com_acc_max_g", "torque_over_frac", "torque_max_ratio",
        "tracking_mm", "bone_cosine", *HARD_TARGETS)

#: One job: robot, mode, clip, seconds, fps, variant name, its overrides.
Job = tuple[str, str, Path, float, float, str, dict[str, object]]


def parse_variant(text: str) -> tuple[str, dict[str, object]]:
    """``NAME:KEY=VALUE,...`` -> (name, {key: value}) (``NAME:`` alone: no overrides). Keys are
    ``CentroidalConfig`` fields, ``refine.`` and a dotted ``RefineConfig`` key for each balance
    mode's refinement (``refine.terms.extra=joint_torque``; several names joined by ``+``), or
    ``feet.`` and a ``FeetConfig`` field of the per-frame solver (``feet.descent_m_s=2``), or
    ``solver.`` and a ``SolverConfig`` field (``solver.extra_components=foot_clearance``; several
    names joined by ``+``), or ``contacts.`` and a ``ContactConfig`` field of the centroidal mode's
    contact detection."""
    name, _, rest = text.partition(":")
    overrides: dict[str, object] = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        key = key.strip()
        if key in ("refine.terms.extra", "solver.extra_components"):
            overrides[key] = tuple(filter(None, value.split("+")))
            continue
        if value.lower() in ("true", "false"):
            overrides[key] = value.lower() == "true"
            continue
        try:
            overrides[key] = float(value)
        except ValueError:
            overrides[key] = value
    return name, overrides


#: The pipeline's configurations as shipped, kept by each worker before its first job changes them.
_SHIPPED: dict[str, tuple[Any, Any]] = {}


def run_one(job: Job) -> dict[str, object]:
    """One (robot, mode, variant, clip) row: the metrics of ``KEYS``, the seconds, the human pelvis's top speed."""
    robot, mode, path, seconds, fps, variant, overrides = job
    from wbr import centroidal, pipeline
    from wbr.io.load import load_clip
    from wbr.metrics import evaluate
    from wbr.pipeline import canonical, solve_clip
    from wbr.robot.model import load_robot
    from wbr.solve.config import FeetConfig, SolverConfig

    # solve_clip plans with wbr.centroidal's DEFAULT_CENTROIDAL (read when it plans) and refines with
    # the pipeline's CENTROIDAL_REFINE, ZMP_REFINE or STATIC_REFINE: this job's variant replaces them,
    # starting from the shipped ones (a worker runs many jobs).
    shipped = _SHIPPED.setdefault("configs", (centroidal.DEFAULT_CENTROIDAL, pipeline.CENTROIDAL_REFINE,
                                              pipeline.CENTROIDAL_CONTACTS, pipeline.ZMP_REFINE,
                                              pipeline.STATIC_REFINE))
    plan = {k: v for k, v in overrides.items() if not k.startswith(("refine.", "feet.", "contacts.", "solver."))}
    ref = {k.removeprefix("refine."): v for k, v in overrides.items() if k.startswith("refine.")}
    feet = {k.removeprefix("feet."): v for k, v in overrides.items() if k.startswith("feet.")}
    cts = {k.removeprefix("contacts."): v for k, v in overrides.items() if k.startswith("contacts.")}
    top = {k.removeprefix("solver."): v for k, v in overrides.items() if k.startswith("solver.")}
    centroidal.DEFAULT_CENTROIDAL = dataclasses.replace(shipped[0], **plan)
    pipeline.CENTROIDAL_REFINE = shipped[1].with_overrides(ref)
    pipeline.ZMP_REFINE = shipped[3].with_overrides(ref)
    pipeline.STATIC_REFINE = shipped[4].with_overrides(ref)
    pipeline.CENTROIDAL_CONTACTS = dataclasses.replace(shipped[2], **cts)

    clip = load_clip(path)
    step = max(1, round(clip.fps / fps)) if fps > 0 else 1
    n = int(seconds * clip.fps / step)
    clip = dataclasses.replace(clip, positions=clip.positions[::step][:n], fps=clip.fps / step)
    model = load_robot(robot)
    t0 = time.perf_counter()
    config = (SolverConfig(balance=mode, feet=dataclasses.replace(FeetConfig(), **feet), **top)
              if feet or top else None)
    steps: list[str] = []
    traj = solve_clip(clip, model, balance=mode, config=config, on_step=lambda s: steps.append(s.name))
    wall = time.perf_counter() - t0
    human = canonical(clip)
    values = evaluate(traj, model, human).values
    pelvis = human.positions[:, 0, :2]
    speed = np.linalg.norm(pelvis[2:] - pelvis[:-2], axis=1) * human.fps / 2.0
    row: dict[str, object] = {"robot": robot, "mode": mode, "variant": variant, "clip": path.name, "seconds": wall,
                              "pelvis_max_m_s": float(speed.max(initial=0.0))}
    row.update({k: float(values.get(k, float("nan"))) for k in KEYS})
    row["hard_ok"] = not hard_target_misses(dict(values))
    # The centroidal mode used its plan (the pass on it ran) / fell back to static balance.
    row["planned"] = "solve.second" in steps
    row["fell_back"] = "fallback" in steps
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", type=Path, nargs="*", help="directories of BVH files or clip files")
    parser.add_argument("--modes", default="static,zmp,centroidal")
    parser.add_argument("--robots", default="talos,g1")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--every", type=int, default=1, help="every k-th clip")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--variant", action="append", default=None,
                        help="NAME:KEY=VALUE,... CentroidalConfig overrides (repeat for several)")
    args = parser.parse_args()
    clips: list[Path] = []
    for path in args.paths or [None]:
        if path is not None and path.is_file():
            clips.append(path)
        else:
            clips.extend(sorted(mocap_dir(path, "cmu").glob("*.bvh"))[:: args.every])
    variants = [parse_variant(v) for v in (args.variant or ["default:"])]
    jobs: list[Job] = [(r, m, c, args.seconds, args.fps, name, over) for c in clips for r in args.robots.split(",")
                       for m in args.modes.split(",") for name, over in variants]
    rows = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for row in pool.map(run_one, jobs):
            rows.append(row)
            print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    print()
    print("| robot | mode | variant | runs | consistent median (worst) | torque-over frames median (worst) "
          "| torque ratio median (max) | hard targets met | root − pelvis max m/s | tracking mm | bone cosine "
          "| s per clip | time ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    first = variants[0][0]
    for r in args.robots.split(","):
        for m in args.modes.split(","):
            base = {x["clip"]: float(x["seconds"]) for x in rows  # type: ignore[arg-type]
                    if x["robot"] == r and x["mode"] == m and x["variant"] == first}
            for name, _ in variants:
                sel = [x for x in rows if x["robot"] == r and x["mode"] == m and x["variant"] == name]
                if not sel:
                    continue
                col = {k: np.array([float(x[k]) for x in sel]) for k in (*KEYS, "seconds", "pelvis_max_m_s")}  # type: ignore[arg-type]
                over = col["root_speed_max_m_s"] - col["pelvis_max_m_s"]
                ratio = [float(x["seconds"]) / base[str(x["clip"])] for x in sel if x["clip"] in base]  # type: ignore[arg-type]
                print(f"| {r} | {m} | {name} | {len(sel)} | {np.median(col['dyn_consistent_frac']):.0%} "
                      f"({col['dyn_consistent_frac'].min():.0%}) | {np.nanmedian(col['torque_over_frac']):.0%} "
                      f"({np.nanmax(col['torque_over_frac']):.0%}) | {np.nanmedian(col['torque_max_ratio']):.2f} "
                      f"({np.nanmax(col['torque_max_ratio']):.2f}) "
                      f"| {sum(bool(x['hard_ok']) for x in sel)}/{len(sel)} | {np.median(over):+.2f} (max {over.max():+.2f}) "
                      f"| {np.median(col['tracking_mm']):.1f} | {np.nanmedian(col['bone_cosine']):.3f} "
                      f"| {np.median(col['seconds']):.1f} | {np.median(ratio) if ratio else float('nan'):.2f} |")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
