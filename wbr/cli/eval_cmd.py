"""``wbr eval`` (compare priors on clips, or judge trajectories from any tool) and ``wbr plot``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click

from wbr.refine.config import METHODS as REFINE_METHODS

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from wbr.report import EvalResult
    from wbr.robot.model import RobotModel
    from wbr.types import HumanClip

CLIP_SUFFIXES = (".npz", ".bvh")


def expand_clips(paths: Sequence[str]) -> list[Path]:
    """Files as given; directories replaced by their ``.npz`` and ``.bvh`` files (sorted, not recursive)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in CLIP_SUFFIXES)
            if not found:
                raise click.UsageError(f"{p}: directory holds no {' or '.join(CLIP_SUFFIXES)} clips")
            out.extend(found)
        else:
            out.append(p)
    return out


def _load_clip(path: Path, skeleton: str | None, units: str | None) -> HumanClip:
    """The clip at ``path`` on the canonical skeleton (BVH or npz, any preset)."""
    from wbr.io.load import load_clip

    return load_clip(path, skeleton=skeleton, units=units)


def _human_contacts(clip: HumanClip) -> NDArray[np.bool_] | None:
    """(T, 2) contacts detected from the human clip, or None when contact detection is unavailable."""
    try:
        from wbr.contacts import detect_contacts
    except ImportError:
        return None
    return detect_contacts(clip).as_array()


def parse_corrupt(ctx: click.Context | None, param: click.Parameter | None, value: str | None) -> tuple[str, ...]:
    """``--corrupt``'s comma-separated presets, each one of ``wbr.corrupt.PRESET_NAMES`` (no repeats)."""
    from wbr.corrupt import PRESET_NAMES

    if value is None:
        return ()
    names = [v.strip() for v in value.split(",")]
    if not all(names):
        raise click.BadParameter(f"expected comma-separated presets among {', '.join(PRESET_NAMES)}; found "
                                 f"an empty name in {value!r}", ctx, param)
    unknown = [n for n in names if n not in PRESET_NAMES]
    if unknown:
        raise click.BadParameter(f"unknown corruption preset(s) {', '.join(map(repr, unknown))}; expected "
                                 f"comma-separated presets among {', '.join(PRESET_NAMES)}", ctx, param)
    if len(set(names)) != len(names):
        raise click.BadParameter(f"a preset is named twice in {value!r}", ctx, param)
    return tuple(names)


def _finish(
    results: Sequence[EvalResult],
    robot: RobotModel,
    out: str,
    plots: bool,
    contacts: Mapping[str, NDArray[np.bool_] | None] | None,
) -> None:
    """Write the report files and print the tables."""
    from wbr.report import write_report
    from wbr.report.tables import aggregate_table, clip_tables, corruption_table, has_corrupted

    known = {k: v for k, v in (contacts or {}).items() if v is not None}
    files = write_report(results, robot, out, human_contacts=known, plots=plots)
    for clip, table in clip_tables(results).items():
        click.echo(f"\n{clip} ({robot.name})\n{table}")
    clips = {r.clip for r in results}
    if len(clips) > 1:
        click.echo(f"\nmean over {len(clips)} clips ({robot.name})\n{aggregate_table(results)}")
    if has_corrupted(results):
        click.echo(f"\nclean and corrupted input, fidelity against the clean clip (mean over {len(clips)} clip(s), "
                   f"{robot.name})\n{corruption_table(results)}")
    click.echo(f"\nwrote {files.report_md}, {files.metrics_csv.name}, {files.metrics_json.name}"
               f" and {len(files.figures)} figure(s) in {Path(out)}")


@click.command("eval")
@click.argument("clips", nargs=-1, type=click.Path(exists=True, path_type=str))
@click.option("-r", "--robot", default=None,
              help="Robot name or problem TOML (default for --trajectory: the file's robot).")
@click.option("--priors", default="ik-only,rotation-copy", show_default=True,
              help="Comma-separated priors to compare.")
@click.option("--balance", default=None, help="Balance mode passed to the solver (static, zmp, centroidal, off).")
@click.option("--refine", type=click.Choice(REFINE_METHODS), default="none", show_default=True,
              help="Whole-clip refinement (none, sqp, nlp); none compares the priors on the per-frame solver "
              "alone (wbr solve refines with sqp by default).")
@click.option("--model", "model_path", default=None, help="Learned-prior checkpoint directory.")
@click.option("--skeleton", default=None, help="Skeleton preset of the clips (detected if omitted).")
@click.option("--units", default=None, help="BVH length unit (auto, cm, m, ...).")
@click.option("--trajectory", "trajectories", multiple=True, type=click.Path(exists=True, dir_okay=False),
              help="Evaluate this trajectory instead of solving; repeatable. Reads wbr's npz, npz-motion "
              "(BeyondMimic), holosoma's qpos npz, GMR's pkl (restricted unpickler: numpy and plain "
              "containers only) and the csv / csv-unitree CSVs.")
@click.option("--quat-order", "quat_order", type=click.Choice(["xyzw", "wxyz"]), default=None,
              help="Root quaternion order of --trajectory files where the format is ambiguous (default: "
              "the format's: GMR xyzw, holosoma wxyz, CSV xyzw); a warning says when it looks wrong.")
@click.option("--trajectory-fps", "trajectory_fps", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Frame rate of --trajectory files that hold none (a CSV without wbr's sidecar, some "
              "holosoma files); overrides the file's.")
@click.option("--clip", "clip_path", default=None, type=click.Path(exists=True, dir_okay=False),
              help="With --trajectory: the human clip it was made from (enables fidelity metrics).")
@click.option("--corrupt", "corrupt", default=None, callback=parse_corrupt, metavar="PRESET[,PRESET...]",
              help="Also solve each clip from corrupted copies of it, one per preset (jitter-1cm, jitter-2.5cm, "
              "missing-5%, swap, occlude-arm, pose-estimator; see docs/learned-prior.md): every prior reads the "
              "corrupted clip, fidelity is measured against the clean one; the report adds a table with one row "
              "per input and prior, the clean input first.")
@click.option("--corrupt-seed", "corrupt_seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the --corrupt draws (the same for every clip).")
@click.option("-o", "--out", default=None,
              help="Output directory (default: wbr_eval; for a batch directory, OUTDIR/report).")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the PNG figures.")
@click.option("--save-trajectories/--no-save-trajectories", default=True, show_default=True,
              help="Also write each solved trajectory to OUT/trajectories/<clip>_<prior>.npz.")
def eval_cmd(
    clips: tuple[str, ...],
    robot: str | None,
    priors: str,
    balance: str | None,
    refine: str,
    model_path: str | None,
    skeleton: str | None,
    units: str | None,
    trajectories: tuple[str, ...],
    quat_order: str | None,
    trajectory_fps: float | None,
    clip_path: str | None,
    corrupt: tuple[str, ...],
    corrupt_seed: int,
    out: str | None,
    plots: bool,
    save_trajectories: bool,
) -> None:
    """Solve each CLIP (files or directories of .npz/.bvh) with each prior and compare the metrics.

    Writes OUT/report.md (a table per clip and a mean table; metrics as rows, priors as columns,
    best value in bold), metrics.csv, metrics.json and PNG plots. With --trajectory, evaluates
    existing trajectories without solving. With --corrupt, each prior also reads pose-estimation-like
    corrupted copies of each clip and is judged against the clean clip. Given the OUTDIR of
    `wbr batch` (a directory with a manifest.jsonl), writes its dataset report from the manifest,
    solving nothing.
    """
    from wbr.report.dataset import is_batch_dir

    if corrupt and (trajectories or (len(clips) == 1 and is_batch_dir(clips[0]))):
        raise click.UsageError("--corrupt corrupts the CLIPS it solves; it does not apply to --trajectory files "
                               "or a batch directory")
    if len(clips) == 1 and not trajectories and is_batch_dir(clips[0]):
        _eval_batch(clips[0], robot, out, plots)
        return
    out = out or "wbr_eval"
    if trajectories:
        if clips:
            raise click.UsageError("give either CLIPS to solve or --trajectory files to evaluate, not both")
        _eval_trajectories(trajectories, robot, clip_path, skeleton, units, out, plots,
                           quat_order=quat_order, fps=trajectory_fps)
        return
    if not clips:
        raise click.UsageError("give CLIP files or directories, or --trajectory FILE")
    if robot is None:
        raise click.UsageError("--robot is required when solving clips (e.g. --robot talos)")
    prior_list = [p.strip() for p in priors.split(",") if p.strip()]
    if not prior_list:
        raise click.UsageError("--priors is empty")
    _eval_clips(expand_clips(clips), robot, prior_list, balance, refine, model_path, skeleton, units, out,
                plots, save_trajectories, corrupt=corrupt, corrupt_seed=corrupt_seed)


def _eval_batch(batch_dir: str, robot: str | None, out: str | None, plots: bool) -> None:
    """The dataset report of a batch directory (from its manifest; nothing is solved)."""
    from wbr.report.dataset import write_dataset_report

    files = write_dataset_report(batch_dir, out, robot=robot, plots=plots)
    click.echo(f"wrote {files.report_md}, {files.clips_csv.name}, {files.dataset_json.name}"
               f" and {len(files.figures)} figure(s) in {files.report_md.parent}")


def _eval_clips(
    paths: Sequence[Path],
    robot_name: str,
    prior_list: Sequence[str],
    balance: str | None,
    refine: str,
    model_path: str | None,
    skeleton: str | None,
    units: str | None,
    out: str,
    plots: bool,
    save_trajectories: bool,
    *,
    corrupt: Sequence[str] = (),
    corrupt_seed: int = 0,
) -> None:
    """Solve every clip with every prior on the same solver, evaluate, report.

    With ``corrupt`` presets, every prior also reads each clip corrupted by each preset
    (``wbr.corrupt``); every trajectory is evaluated against the clean clip.
    """
    import time

    from tqdm import tqdm

    from wbr.corrupt import CLEAN, corrupt_clip, get_preset
    from wbr.io.trajectory import save_trajectory_npz
    from wbr.metrics import evaluate
    from wbr.pipeline import solve_clip
    from wbr.report import EvalResult, slug
    from wbr.robot.model import load_robot

    robot = load_robot(robot_name)
    loaded = [(p.stem, _load_clip(p, skeleton, units)) for p in paths]
    # Every corrupted input is made before anything is solved: a clip too short for a preset
    # stops the command before it writes anything.
    inputs: list[tuple[str, HumanClip, list[tuple[str, HumanClip]]]] = []
    for path, (name, clip) in zip(paths, loaded):
        variants = [(CLEAN, clip)]
        for preset in corrupt:
            try:
                variants.append((preset, corrupt_clip(clip, get_preset(preset, corrupt_seed), str(path)).clip))
            except ValueError as exc:
                raise click.BadParameter(f"preset {preset!r}: {exc}", param_hint="--corrupt") from exc
        inputs.append((name, clip, variants))
    results: list[EvalResult] = []
    contacts: dict[str, NDArray[np.bool_] | None] = {}
    total = len(loaded) * len(prior_list) * (1 + len(corrupt))
    with tqdm(total=total, desc="clips × inputs × priors", unit="solve", leave=False) as bar:
        for name, clean, variants in inputs:
            contacts[name] = _human_contacts(clean)
            for inp, clip in variants:
                for prior in prior_list:
                    bar.set_postfix_str(f"{name} / {inp} / {prior}")
                    t0 = time.perf_counter()
                    if balance is None:  # the solver's default mode
                        traj = solve_clip(clip, robot_name, prior, refine=refine, model_path=model_path)
                    else:
                        traj = solve_clip(
                            clip, robot_name, prior, balance=balance, refine=refine, model_path=model_path
                        )
                    elapsed = time.perf_counter() - t0
                    result = EvalResult(name, prior, evaluate(traj, robot, clean), traj,
                                        traj.wall_time_s or elapsed, input=inp)
                    if save_trajectories:
                        save_trajectory_npz(traj, Path(out) / "trajectories" / f"{slug(name)}_{slug(result.label)}.npz")
                    results.append(result)
                    bar.update(1)
    _finish(results, robot, out, plots, contacts)


def _eval_trajectories(
    paths: Sequence[str],
    robot_name: str | None,
    clip_path: str | None,
    skeleton: str | None,
    units: str | None,
    out: str,
    plots: bool,
    *,
    quat_order: str | None = None,
    fps: float | None = None,
) -> None:
    """Evaluate existing trajectory files (no solving), optionally against one human clip."""
    from wbr.io.foreign import load_any_trajectory
    from wbr.metrics import evaluate
    from wbr.report import EvalResult
    from wbr.robot.model import load_robot

    clip = _load_clip(Path(clip_path), skeleton, units) if clip_path else None
    named = load_robot(robot_name) if robot_name else None
    trajs = [
        (Path(p), load_any_trajectory(
            p, robot=named.name if named else "", robot_joints=named.joint_names if named else (),
            quat_order=quat_order, fps=fps,
        ))
        for p in paths
    ]
    names = {robot_name} if robot_name else {t.robot for _, t in trajs}
    if not robot_name and "" in names:
        raise click.UsageError("a trajectory file names no robot: give --robot")
    if len(names) != 1:
        raise click.UsageError(
            f"trajectories are for different robots {sorted(names)}: evaluate them separately"
        )
    robot = load_robot(names.pop())
    results: list[EvalResult] = []
    labels: set[str] = set()
    for path, traj in trajs:
        label = traj.prior or path.stem
        if label in labels:
            label = path.stem
        labels.add(label)
        clip_label = Path(clip_path).stem if clip_path else path.stem
        results.append(EvalResult(clip_label, label, evaluate(traj, robot, clip), traj, traj.wall_time_s))
    contacts = {results[0].clip: _human_contacts(clip)} if clip is not None else None
    _finish(results, robot, out, plots, contacts)


@click.command("plot")
@click.argument("trajectory", type=click.Path(exists=True, dir_okay=False))
@click.option("-r", "--robot", default=None, help="Robot (default: the one named in the file).")
@click.option("--clip", "clip_path", default=None, type=click.Path(exists=True, dir_okay=False),
              help="Human clip, for its contact timeline.")
@click.option("-o", "--out", default=".", show_default=True, help="Output directory.")
def plot_cmd(trajectory: str, robot: str | None, clip_path: str | None, out: str) -> None:
    """Write the PNG plots of one TRAJECTORY (any format --trajectory reads): joints against limits,
    foot height with contacts, dynamics."""
    from wbr.io.foreign import load_any_trajectory
    from wbr.metrics import evaluate
    from wbr.report import EvalResult, trajectory_plots
    from wbr.robot.model import load_robot

    named = load_robot(robot) if robot else None
    traj = load_any_trajectory(
        trajectory, robot=named.name if named else "", robot_joints=named.joint_names if named else ()
    )
    name = robot or traj.robot
    if not name:
        raise click.UsageError(f"{trajectory} names no robot: give --robot")
    model = load_robot(name)
    clip = _load_clip(Path(clip_path), None, None) if clip_path else None
    hc = _human_contacts(clip) if clip is not None else None
    stem = Path(trajectory).stem
    result = EvalResult(stem, traj.prior or "trajectory", evaluate(traj, model, clip), traj)
    for p in trajectory_plots(result, model, out, hc):
        click.echo(f"wrote {p}")


COMMANDS = [eval_cmd, plot_cmd]

__all__ = ["COMMANDS", "eval_cmd", "expand_clips", "plot_cmd"]
