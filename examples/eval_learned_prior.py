"""A learned prior against the copying priors through the default pipeline, on its held-out clips.

Run from the repository root:

    python examples/eval_learned_prior.py models/talos_unit [CMU_DIR] --corrupt pose-estimator

Each held-out clip of the model (its ``split.json``) is read from CMU_DIR (default
$WBR_MOCAP_DIR/cmu), resampled to 30 fps and cut to its first ``--seconds`` (10); every prior
(``ik-only``, ``rotation-copy``, ``learned`` with this model) reads it clean and corrupted by each
preset (``wbr.corrupt``, seed ``--corrupt-seed``), goes through the default pipeline (default
balance, default refinement: what ``wbr solve`` does) and is judged against the clean clip, as
``wbr eval --corrupt`` judges it. ``--seeds N`` corrupts every clip with N seeds (``--corrupt-seed``
and the N - 1 after it), each a run. Besides the solved motion, the report judges the prior's own
targets (planted feet included: what the solver is given) against the clean clip, and counts, per
corrupted input, the runs in which the learned prior's solved motion beats rotation copy's: the
solver is chaotic, and one run that falls into a failure mode moves a mean over a few clips.
Writes ``solver_eval.md`` into the model directory (the card includes it; rewrite the card with
``wbr train ... --evaluate-only``) and prints it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from mocap_corpus import mocap_dir
from tqdm import tqdm

from wbr.corrupt import CLEAN, corrupt_clip, get_preset
from wbr.io.atomic import atomic_open
from wbr.io.load import load_clip
from wbr.io.resample import resample_clip
from wbr.learn.card import SOLVER_EVAL_FILE
from wbr.learn.checkpoint import load_model
from wbr.learn.train import CORPUS_ENV, portable_dir
from wbr.metrics import evaluate
from wbr.metrics.fidelity import bone_cosine, end_effector_error
from wbr.pipeline import DEFAULT_BALANCE, DEFAULT_REFINE, canonical, solve_clip
from wbr.report import EvalResult
from wbr.report.tables import aggregate_table, corruption_table
from wbr.robot.model import load_robot

PRIORS = ("ik-only", "rotation-copy", "learned")


def _portable(arg: str) -> str:
    """A command-line argument as the report shows it: the corpus spelt ``$WBR_MOCAP_DIR``."""
    spelt = portable_dir(arg)
    return f'"{spelt}"' if spelt.startswith(f"${CORPUS_ENV}/") else shlex.quote(arg)


def head_to_head(results: list[EvalResult], presets: list[str]) -> str:
    """Markdown: per corrupted input and copying prior, how many runs the learned prior wins."""
    lines = [("| input | against | bone cosine: learned higher | median difference | "
             "hands/feet: learned lower | median difference [leg] |"), "|---|---|---:|---:|---:|---:|"]
    by = {(r.input, r.prior, r.clip): dict(r.metrics.values) for r in results}
    for inp in presets:
        runs = sorted({r.clip for r in results if r.input == inp})
        for other in PRIORS[:-1]:
            d_bone = np.array([by[(inp, "learned", c)]["bone_cosine"] - by[(inp, other, c)]["bone_cosine"] for c in runs])
            d_ee = np.array([by[(inp, "learned", c)]["end_effector_err"] - by[(inp, other, c)]["end_effector_err"]
                             for c in runs])
            lines.append(f"| {inp} | {other} | {int(np.sum(d_bone > 0))} of {len(runs)} | {np.median(d_bone):+.4f} | "
                         f"{int(np.sum(d_ee < 0))} of {len(runs)} | {np.median(d_ee):+.4f} |")
    return "\n".join(lines)


def targets_table(rows: list[tuple[str, str, dict[str, float]]]) -> str:
    """Markdown: mean bone cosine and hands/feet error of each prior's targets, per input."""
    lines = ["| input | prior | bone direction cosine [-] ↑ | hands/feet error (leg lengths) [leg] ↓ |",
             "|---|---|---:|---:|"]
    for inp in dict.fromkeys(r[0] for r in rows):
        means = {p: [float(np.mean([v[k] for i, q, v in rows if i == inp and q == p]))
                     for k in ("bone_cosine", "end_effector_err")] for p in PRIORS}
        best_bone = max(m[0] for m in means.values())
        best_ee = min(m[1] for m in means.values())
        for p, (bone, ee) in means.items():
            b = f"**{bone:.4f}**" if bone == best_bone else f"{bone:.4f}"
            e = f"**{ee:.4f}**" if ee == best_ee else f"{ee:.4f}"
            lines.append(f"| {inp} | {p} | {b} | {e} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path, help="model directory (models/<robot>_<method>)")
    ap.add_argument("data", nargs="?", default=None, help="CMU clip directory (default $WBR_MOCAP_DIR/cmu)")
    ap.add_argument("--corrupt", default="pose-estimator", help="comma-separated presets of wbr.corrupt")
    ap.add_argument("--corrupt-seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=1, help="corruption seeds per clip (from --corrupt-seed on)")
    ap.add_argument("--seconds", type=float, default=10.0, help="first seconds of each clip (0: whole)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--clips", nargs="+", type=Path, default=None,
                    help="clip files to evaluate instead of the model's held-out CMU clips (e.g. another corpus)")
    ap.add_argument("-o", "--output", type=Path, default=None,
                    help="markdown file to write (default: the model's solver_eval.md)")
    args = ap.parse_args()
    if args.seeds < 1:
        raise SystemExit(f"error: --seeds must be at least 1, found {args.seeds}")
    seeds = list(range(args.corrupt_seed, args.corrupt_seed + args.seeds))
    loaded = load_model(args.model)
    robot_name = loaded.config.robot
    robot = load_robot(robot_name)
    split = json.loads((args.model / "split.json").read_text())
    presets = [p for p in args.corrupt.split(",") if p]
    if args.clips:
        paths = list(args.clips)
        what = "clips"
    else:
        data_dir = mocap_dir(args.data, "cmu")
        paths = [data_dir / f"{name}.bvh" for name in split["heldout"]]
        what = "held-out clips"
    clips = []
    for path in paths:
        name = path.stem
        if not path.is_file():
            raise SystemExit(f"error: {path}: clip {name!r} not found")
        clip = resample_clip(load_clip(path), args.fps)
        if args.seconds > 0:
            clip = dataclasses.replace(clip, positions=clip.positions[: round(args.seconds * args.fps)])
        clips.append((name, clip))
    results: list[EvalResult] = []
    target_rows: list[tuple[str, str, dict[str, float]]] = []  # (input, prior, the targets' fidelity)
    total = len(clips) * len(PRIORS) * (1 + len(presets) * len(seeds))
    t0 = time.perf_counter()
    with tqdm(total=total, desc=f"{robot_name} runs x priors", unit="solve") as bar:
        for name, clean in clips:
            human = canonical(clean).positions
            inputs = [(CLEAN, name, clean)] + [
                (p, name if len(seeds) == 1 else f"{name}/{seed}",
                 corrupt_clip(clean, get_preset(p, seed), name).clip)
                for p in presets for seed in seeds
            ]
            for inp, run, clip in inputs:
                for prior in PRIORS:
                    model = str(args.model) if prior == "learned" else None
                    traj = solve_clip(clip, robot, prior, model_path=model)
                    # The trajectory carries the planted targets its solver was given.
                    target_rows.append((inp, prior, {**bone_cosine(human, traj.targets),
                                                     **end_effector_error(human, traj.targets)}))
                    results.append(EvalResult(run, prior, evaluate(traj, robot, clean), None,
                                              traj.wall_time_s, input=inp))
                    bar.update(1)
    frames = sum(len(c.positions) for _, c in clips)
    seed_text = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}, {len(seeds)} runs per clip"
    command = "python examples/eval_learned_prior.py " + " ".join(_portable(a) for a in sys.argv[1:])
    text = "\n".join([
        f"## Human to {robot_name} through the default pipeline ({what})",
        "",
        (f"`{command}`: the {len(clips)} {what} "
        f"({', '.join(n for n, _ in clips)}) at {args.fps:g} fps, first {args.seconds:g} s of each "
        f"({frames} frames), every prior through the default pipeline (balance {DEFAULT_BALANCE}, "
        f"refinement {DEFAULT_REFINE}); corrupted inputs: {', '.join(presets) or 'none'} "
        f"({seed_text}), fidelity against the clean clip. Means over the runs; best of each "
        f"input in bold. {time.perf_counter() - t0:.0f} s wall time."),
        "",
        corruption_table(results),
        "",
        ("Head to head, per corrupted input: the runs (clip × seed) in which the learned prior's solved "
        "motion has the higher bone-direction cosine / the lower hands/feet error than each copying prior's, "
        "and the median over the runs of the difference (learned minus the other):"),
        "",
        head_to_head(results, presets),
        "",
        ("The priors' own targets (planted feet included: what the solver is given), against the clean "
        "clip, no solver (means over the runs):"),
        "",
        targets_table(target_rows),
        "",
        "Every metric, clean input only (mean over the clips):",
        "",
        aggregate_table([r for r in results if r.input == CLEAN]),
        "",
    ])
    with atomic_open(args.output or args.model / SOLVER_EVAL_FILE, "w") as fh:
        fh.write(text)
    print(text)


if __name__ == "__main__":
    main()
