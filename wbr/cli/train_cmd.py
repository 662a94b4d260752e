"""``wbr train``: train a learned prior (CycleGAN or UNIT) for one robot, evaluate it, write its card."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import click

from wbr.learn.config import LR_SCHEDULES
from wbr.learn.config import METHODS as LEARN_METHODS

log = logging.getLogger(__name__)


def _default_cache() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wbr" / "learn"


def _channels(value: str) -> tuple[int, int, int]:
    parts = [int(v) for v in value.split(",")]
    if len(parts) != 3 or min(parts) <= 0:
        raise click.BadParameter(f"expected three positive integers like 16,32,64, found {value!r}")
    return (parts[0], parts[1], parts[2])


@click.command("train")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Corpus directory of BVH or npz clips (human domain).")
@click.option("--robot", required=True, help="Robot name (problem file).")
@click.option("--method", type=click.Choice(LEARN_METHODS), default="unit", show_default=True)
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Model directory to write (config.json, model.pt, split.json, curves, card.md).")
@click.option("--steps", type=int, default=None, help="Optimiser steps (default from the config).")
@click.option("--batch-size", type=int, default=None)
@click.option("--window", type=int, default=None, help="Frames per training window (multiple of 8, default 64).")
@click.option("--channels", default=None, help="Encoder channels, three integers (e.g. 16,32,64).")
@click.option("--lr", type=float, default=None, help="Initial learning rate (default from the config).")
@click.option("--lr-schedule", type=click.Choice(LR_SCHEDULES), default=None,
              help="Learning-rate schedule (default cosine: from --lr down to 5 % of it).")
@click.option("--lambda-adv", type=click.FloatRange(0.0), default=None,
              help="Weight of the adversarial (GAN) generator term (default 1).")
@click.option("--corrupt-fraction", type=click.FloatRange(0.0, 1.0), default=None,
              help="Fraction of human windows the encoder reads corrupted like pose-estimator output "
                   "(default 0.7; 0 trains on clean input only).")
@click.option("--mirror/--no-mirror", default=None, help="Mirror human windows left/right (default on).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--threads", type=int, default=2, show_default=True, help="torch CPU threads.")
@click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Cache of converted clips and robot windows (default ~/.cache/wbr/learn).")
@click.option("--resume", is_flag=True, help="Continue from the checkpoint in the output directory.")
@click.option("--evaluate-only", is_flag=True,
              help="Do not train: re-evaluate the model in --output (with its siblings) and rewrite its card.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def train_cmd(
    data_dir: Path,
    robot: str,
    method: str,
    out_dir: Path,
    steps: int | None,
    batch_size: int | None,
    window: int | None,
    channels: str | None,
    lr: float | None,
    lr_schedule: str | None,
    lambda_adv: float | None,
    corrupt_fraction: float | None,
    mirror: bool | None,
    seed: int,
    threads: int,
    cache_dir: Path | None,
    resume: bool,
    evaluate_only: bool,
    no_progress: bool,
) -> None:
    """Train a learned prior on unpaired human and robot motion (see docs/learned-prior.md)."""
    import dataclasses

    import torch

    from wbr.learn.config import LearnConfig
    from wbr.learn.train import prepare_data, train

    torch.set_num_threads(threads)
    cfg = LearnConfig(method=method, robot=robot, seed=seed)
    overrides: dict[str, object] = {}
    if steps is not None:
        overrides["steps"] = steps
    if batch_size is not None:
        overrides["batch_size"] = batch_size
    if window is not None:
        overrides["window"] = window
    if channels is not None:
        overrides["channels"] = _channels(channels)
    if lr is not None:
        overrides["lr"] = lr
    if lr_schedule is not None:
        overrides["lr_schedule"] = lr_schedule
    if lambda_adv is not None:
        overrides["lambda_adv"] = lambda_adv
    augment = cfg.augment
    if corrupt_fraction is not None:
        augment = dataclasses.replace(augment, corrupt_fraction=corrupt_fraction)
    if mirror is not None:
        augment = dataclasses.replace(augment, mirror=mirror)
    overrides["augment"] = augment
    cfg = dataclasses.replace(cfg, **overrides)  # type: ignore[arg-type]  # the overrides are LearnConfig fields, validated by it
    if evaluate_only:
        from wbr.learn.checkpoint import load_model

        cfg = load_model(out_dir).config  # evaluate with the model's own window, fps and seed
    cache = cache_dir or _default_cache()
    click.echo(f"preparing data from {data_dir} for {robot} (cache {cache}) ...", err=True)
    data = prepare_data(cfg, data_dir, cache)
    click.echo(
        f"{len(data.train_clips)} training clips, {len(data.heldout_clips)} held out; "
        f"{len(data.human)} human and {len(data.robot)} robot windows ({data.robot_source})",
        err=True,
    )
    if not evaluate_only:
        bar = None
        if not no_progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.steps, desc=f"train {robot} {method}", unit="step")

        def progress(step: int, vals: dict[str, float]) -> None:
            if bar is not None:
                bar.n = step
                bar.set_postfix(d=f"{vals['loss_d']:.3f}", g=f"{vals['loss_g']:.3f}", refresh=False)
                bar.update(0)

        result = train(cfg, data, out_dir, resume=resume, progress=progress)
        if bar is not None:
            bar.close()
        click.echo(f"trained {result.steps} steps in {result.train_time_s / 60:.1f} min -> {out_dir}", err=True)
    table = evaluate_and_card(out_dir, data)
    click.echo(table)


def evaluate_and_card(out_dir: Path, data: object) -> str:
    """Evaluate the model in ``out_dir`` with its sibling models of the same robot; rewrite their cards."""
    from wbr.errors import CheckpointError
    from wbr.learn.card import write_card
    from wbr.learn.checkpoint import load_model
    from wbr.learn.evaluate import denoising_table, protocol_table

    main = load_model(out_dir)
    robot = main.config.robot
    models = {}
    for method, label in (("cyclegan", "CycleGAN"), ("unit", "UNIT")):
        path = Path(out_dir).parent / f"{robot}_{method}"
        if path.resolve() == Path(out_dir).resolve():
            models[label] = main
            continue
        try:
            sibling = load_model(path)
        except CheckpointError:
            continue
        if sibling.meta.get("heldout_clips") == main.meta.get("heldout_clips"):
            models[label] = sibling
    if main not in models.values():
        models[{"unit": "UNIT", "cyclegan": "CycleGAN"}[main.config.method]] = main
    table = protocol_table(
        {k: v.model for k, v in models.items()}, data.train_positions, data.heldout,  # type: ignore[attr-defined]  # a Dataset, or a cached one of the same fields
        data.robot_lengths_m, robot, window=main.config.window, fps=main.config.fps,  # type: ignore[attr-defined]  # likewise
        bone_scale=main.config.bone_scale,
    )
    md = table.to_markdown()
    denoise = denoising_table(
        {k: v.model for k, v in models.items()}, data.heldout, data.robot_lengths_m, robot,  # type: ignore[attr-defined]  # as above
        window=main.config.window, fps=main.config.fps,
    )
    note = (
        "Rotation copy lays the corrupted window's bone directions on the robot's bones, so its row is what "
        "the corruption costs a copying prior; a learned row below it on a corrupted column means the network "
        "removed part of the corruption. `wbr eval --corrupt` measures the same through the whole-body solver "
        "(below, when solver_eval.md is present)."
    )
    extra = f"## Corrupted input (held-out windows, the network alone)\n\n{denoise.to_markdown()}\n\n{note}"
    for loaded in models.values():
        write_card(loaded, md, extra)
    return md + "\n\n" + denoise.to_markdown()


COMMANDS = [train_cmd]
