"""Training loop of the learned prior (least-squares GAN, CycleGAN or UNIT variant).

Every random draw is derived from ``config.seed`` and the step number, so a run is repeatable and
``resume`` continues exactly where a checkpoint left off.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from wbr.errors import CheckpointError
from wbr.io.atomic import atomic_open
from wbr.learn import losses
from wbr.learn.augment import human_batch
from wbr.learn.checkpoint import load_model, load_train_state, save_model, save_train_state
from wbr.learn.config import LearnConfig
from wbr.learn.dataset import (
    WindowSet,
    load_corpus,
    make_windows,
    robot_keypoints_cached,
    split_clips,
)
from wbr.learn.features import body_scale_m, features_from_positions
from wbr.learn.model import Retargeter, compose, create_model
from wbr.robot.kinematics import rest_keypoints
from wbr.robot.model import RobotModel, load_robot
from wbr.skeleton import bone_lengths

log = logging.getLogger(__name__)

LOSS_NAMES = ("loss_d", "loss_g", "adv", "rec", "kl", "latent_cycle", "cycle")
CURVE_FILE = "training.csv"
PLOT_FILE = "training.png"
SPLIT_FILE = "split.json"


@dataclass(frozen=True)
class TrainingData:
    """Windows of both domains and the split they come from.

    Attributes:
        human: human windows of the training clips (their own bodies; resized per batch).
        robot: robot windows (keypoints the robot reached on the training clips).
        robot_lengths: (17,) robot bone lengths divided by its body scale (l_B).
        robot_lengths_m: (17,) robot bone lengths (metres), from its nominal pose.
        train_clips: names of the training clips.
        heldout_clips: names of the held-out clips (never used in training).
        heldout: held-out clip name -> (T, 18, 3) canonical positions (for evaluation only).
        train_positions: training clip name -> (T, 18, 3) canonical positions.
        robot_source: how the robot windows were made.
        data_dir: corpus directory.
    """

    human: WindowSet
    robot: WindowSet
    robot_lengths: NDArray[np.float64]
    robot_lengths_m: NDArray[np.float64]
    train_clips: tuple[str, ...]
    heldout_clips: tuple[str, ...]
    heldout: dict[str, NDArray[np.float64]]
    train_positions: dict[str, NDArray[np.float64]]
    robot_source: str
    data_dir: str

    @property
    def human_positions(self) -> list[NDArray[np.float64]]:
        """(T, 18, 3) positions of each training clip, indexed like ``human.clip_index``."""
        return list(self.train_positions.values())


def robot_rest_lengths(robot: RobotModel) -> NDArray[np.float64]:
    """(17,) bone lengths of the robot's nominal pose (metres)."""
    return np.asarray(bone_lengths(rest_keypoints(robot)), dtype=np.float64)


def prepare_data(config: LearnConfig, data_dir: str | Path, cache_dir: str | Path | None) -> TrainingData:
    """Load the corpus, split it by clip, build human and robot windows (cached)."""
    cache = Path(cache_dir) if cache_dir is not None else None
    clips = load_corpus(Path(data_dir), config.fps, cache)
    clips = {n: p for n, p in clips.items() if len(p) >= config.window}
    train_names, held_names = split_clips(list(clips), config.heldout_fraction, config.seed)
    train = {n: clips[n] for n in train_names}
    robot = load_robot(config.robot)
    robot_m = robot_rest_lengths(robot)
    robot_kp, source = robot_keypoints_cached(train, robot, config.fps, cache)
    stride = max(config.window // 8, 1)
    human = make_windows([features_from_positions(p, config.fps) for p in train.values()], config.window, stride)
    rob_feats = [features_from_positions(p, config.fps) for p in robot_kp.values()]
    robot_w = make_windows(rob_feats, config.window, stride)
    robot_w = WindowSet(
        robot_w.directions, robot_w.root, np.tile(robot_m, (len(robot_w), 1)), robot_w.yaw,
        robot_w.clip_index, robot_w.start,
    )
    log.info("windows: %d human, %d robot (%s)", len(human), len(robot_w), source)
    return TrainingData(
        human, robot_w, robot_m / body_scale_m(robot_m), robot_m, tuple(train_names), tuple(held_names),
        {n: clips[n] for n in held_names}, train, source, portable_dir(data_dir),
    )


#: The environment variable that names the mocap corpus (the example scripts read it too).
CORPUS_ENV = "WBR_MOCAP_DIR"


def portable_dir(path: str | Path) -> str:
    """``path`` as written into a checkpoint: below ``$WBR_MOCAP_DIR`` it is spelt with the variable,
    so that a shipped card names no directory of the machine that trained it."""
    root = os.environ.get(CORPUS_ENV)
    resolved = Path(path).resolve()
    if root:
        try:
            return f"${CORPUS_ENV}/{resolved.relative_to(Path(root).resolve()).as_posix()}"
        except ValueError:
            pass
    return str(path)


def robot_batch(
    rng: np.random.Generator, windows: WindowSet, size: int, lengths: NDArray[np.float64]
) -> tuple[torch.Tensor, torch.Tensor]:
    """A batch of robot windows on the robot's bone lengths: x (B, T, 18, 3), l (B, 17)."""
    idx = rng.integers(0, len(windows), size=size)
    l_t = torch.as_tensor(np.tile(lengths, (size, 1)), dtype=torch.float32)
    x = compose(torch.as_tensor(windows.directions[idx]), l_t, torch.as_tensor(windows.root[idx]))
    return x, l_t


def generator_losses(
    model: Retargeter,
    config: LearnConfig,
    xa: torch.Tensor,
    la: torch.Tensor,
    xb: torch.Tensor,
    lb: torch.Tensor,
    noise: torch.Generator,
    xa_target: torch.Tensor | None = None,
) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
    """Generator-side loss terms of one batch, and the two translations (fake_b, fake_a).

    A is the human domain (many bodies), B the robot; both directions are trained, so every body is a
    source and every body a target. ``xa`` is what the encoder reads, ``xa_target`` (default ``xa``)
    the clean motion it must reconstruct: a corrupted input is denoised (``wbr.learn.augment``).
    """
    enc, dec, disc = model.encoder, model.decode, model.discriminator
    target_a = xa if xa_target is None else xa_target
    zero = torch.zeros(())
    terms = dict.fromkeys(("adv", "rec", "kl", "latent_cycle", "cycle"), zero)
    mu_a, mu_b = enc(xa), enc(xb)
    if config.method == "unit":
        za = mu_a + config.latent_noise * torch.randn(mu_a.shape, generator=noise)
        zb = mu_b + config.latent_noise * torch.randn(mu_b.shape, generator=noise)
        fake_b, fake_a = dec(za, lb, xa), dec(zb, la, xb)
        terms["rec"] = losses.pose_squared_error(dec(za, la, xa), target_a) + losses.pose_squared_error(
            dec(zb, lb, xb), xb
        )
        terms["kl"] = losses.latent_kl_unit_variance(mu_a) + losses.latent_kl_unit_variance(mu_b)
        terms["latent_cycle"] = losses.latent_cycle(mu_a, enc(fake_b)) + losses.latent_cycle(mu_b, enc(fake_a))
    else:
        fake_b, fake_a = dec(mu_a, lb, xa), dec(mu_b, la, xb)
        terms["cycle"] = losses.pose_squared_error(dec(enc(fake_b), la, fake_b), target_a) + losses.pose_squared_error(
            dec(enc(fake_a), lb, fake_a), xb
        )
    terms["adv"] = losses.lsgan_generator(disc(fake_b, lb)) + losses.lsgan_generator(disc(fake_a, la))
    return terms, fake_b, fake_a


def total_generator_loss(config: LearnConfig, terms: dict[str, torch.Tensor]) -> torch.Tensor:
    """Weighted sum of the generator terms."""
    return (
        config.lambda_adv * terms["adv"]
        + config.lambda_rec * terms["rec"]
        + config.lambda_kl * terms["kl"]
        + config.lambda_latent_cycle * terms["latent_cycle"]
        + config.lambda_cycle * terms["cycle"]
    )


def step_generators(config: LearnConfig, seed: int, step: int) -> tuple[np.random.Generator, torch.Generator]:
    """The random generators of one step, derived from (seed, step) only."""
    noise = torch.Generator().manual_seed(seed * 1_000_003 + step)
    return np.random.default_rng([seed, step]), noise


def train_step(
    model: Retargeter,
    config: LearnConfig,
    opt_g: torch.optim.Optimizer,
    opt_d: torch.optim.Optimizer,
    data: TrainingData,
    step: int,
) -> dict[str, float]:
    """One discriminator update and one generator update at the schedule's learning rate; returns
    the loss values."""
    rng, noise = step_generators(config, config.seed, step)
    for opt in (opt_g, opt_d):
        for group in opt.param_groups:
            group["lr"] = config.lr_at(step)
    idx = rng.integers(0, len(data.human), size=config.batch_size)
    batch = human_batch(
        rng, data.human_positions, data.human.clip_index[idx], data.human.start[idx], data.human.lengths_m[idx],
        config.window, config.fps, config.bone_scale, config.augment,
    )
    xa, la, xa_clean = batch.x_input, batch.lengths, batch.x_target
    xb, lb = robot_batch(rng, data.robot, config.batch_size, data.robot_lengths)
    terms, fake_b, fake_a = generator_losses(model, config, xa, la, xb, lb, noise, xa_clean)
    loss_g = total_generator_loss(config, terms)
    opt_g.zero_grad()
    loss_g.backward()
    opt_g.step()
    disc = model.discriminator
    loss_d = losses.lsgan_discriminator(disc(xb, lb), disc(fake_b.detach(), lb)) + losses.lsgan_discriminator(
        disc(xa_clean, la), disc(fake_a.detach(), la)
    )
    opt_d.zero_grad()
    loss_d.backward()
    opt_d.step()
    out = {k: float(v.detach()) for k, v in terms.items()}
    out["loss_g"] = float(loss_g.detach())
    out["loss_d"] = float(loss_d.detach())
    return out


def make_optimizers(model: Retargeter, config: LearnConfig) -> tuple[torch.optim.Adam, torch.optim.Adam]:
    """Adam for encoder+decoder and for the discriminator (beta1 = 0.5, as usual for GANs)."""
    gen_params = list(model.encoder.parameters()) + list(model.decoder.parameters())
    opt_g = torch.optim.Adam(gen_params, lr=config.lr, betas=(0.5, 0.999))
    opt_d = torch.optim.Adam(model.discriminator.parameters(), lr=config.lr, betas=(0.5, 0.999))
    return opt_g, opt_d


@dataclass(frozen=True)
class TrainResult:
    """What a training run produced.

    Attributes:
        directory: the model directory.
        steps: steps done in total.
        train_time_s: training wall time over all runs (seconds, data preparation excluded).
        curve: rows of the training curve (step and the mean of each loss since the previous row).
    """

    directory: Path
    steps: int
    train_time_s: float
    curve: tuple[dict[str, float], ...]


def _read_curve(path: Path, upto: int) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh) if float(row["step"]) <= upto]


def write_curve(directory: Path, curve: list[dict[str, float]]) -> None:
    """Write the training curve as CSV and PNG (log-scale losses against steps)."""
    cols = ["step", *LOSS_NAMES, "elapsed_s"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols)
    writer.writeheader()
    for row in curve:
        writer.writerow({c: f"{row.get(c, 0.0):.6g}" for c in cols})
    with atomic_open(directory / CURVE_FILE, "w") as fh:
        fh.write(buf.getvalue())
    if not curve:
        return
    # Imported here: matplotlib is needed for the plot only, and the Agg backend must be chosen before pyplot.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=80)
    steps = [r["step"] for r in curve]
    for name in LOSS_NAMES:
        vals = [r.get(name, 0.0) for r in curve]
        if any(v > 0 for v in vals):
            ax.plot(steps, [max(v, 1e-8) for v in vals], label=name)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png")
    plt.close(fig)
    with atomic_open(directory / PLOT_FILE, "wb") as fh:
        fh.write(png.getvalue())


def write_split(directory: Path, data: TrainingData, config: LearnConfig) -> None:
    """Write split.json: training and held-out clip names (split by clip, seeded)."""
    doc = {
        "data_dir": data.data_dir,
        "seed": config.seed,
        "heldout_fraction": config.heldout_fraction,
        "train": list(data.train_clips),
        "heldout": list(data.heldout_clips),
    }
    with atomic_open(directory / SPLIT_FILE, "w") as fh:
        fh.write(json.dumps(doc, indent=2) + "\n")


def train(
    config: LearnConfig,
    data: TrainingData,
    out_dir: str | Path,
    resume: bool = False,
    progress: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train (or resume training) a model and write it, its curve and its split to ``out_dir``.

    Args:
        config: the configuration (on resume, must equal the saved one except ``steps``).
        data: training data from ``prepare_data``.
        out_dir: model directory (created).
        resume: continue from the checkpoint in ``out_dir``.
        progress: called after each step with (step, losses).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = create_model(config)
    opt_g, opt_d = make_optimizers(model, config)
    start, prior_time, prior_cpu = 0, 0.0, 0.0
    curve: list[dict[str, float]] = []
    if resume:
        loaded = load_model(out)
        saved = loaded.config.to_dict()
        mine = config.to_dict()
        diff = sorted(k for k in mine if k != "steps" and mine[k] != saved[k])
        if diff:
            raise CheckpointError(f"{out}: cannot resume, config fields differ from the checkpoint: {diff}")
        model.load_state_dict(loaded.model.state_dict())
        state = load_train_state(out)
        opt_g.load_state_dict(state["opt_g"])
        opt_d.load_state_dict(state["opt_d"])
        start = int(state["step"])
        prior_time = float(loaded.meta.get("train_time_s", 0.0))
        prior_cpu = float(loaded.meta.get("cpu_time_s", 0.0))
        curve = _read_curve(out / CURVE_FILE, start)
        log.info("resuming %s at step %d", out, start)
    write_split(out, data, config)
    model.train()
    t0 = time.perf_counter()
    c0 = time.process_time()
    acc: dict[str, float] = dict.fromkeys(LOSS_NAMES, 0.0)
    n_acc = 0

    def checkpoint(step: int) -> None:
        meta = training_meta(config, data, prior_time + time.perf_counter() - t0, step)
        meta["cpu_time_s"] = round(prior_cpu + time.process_time() - c0, 2)
        save_model(out, model, tuple(data.robot_lengths), meta)
        save_train_state(out, step, {"opt_g": opt_g, "opt_d": opt_d})
        write_curve(out, curve)

    for step in range(start, config.steps):
        vals = train_step(model, config, opt_g, opt_d, data, step)
        for k in LOSS_NAMES:
            acc[k] += vals[k]
        n_acc += 1
        done = step + 1
        if done % config.log_every == 0 or done == config.steps:
            row = {"step": float(done), **{k: acc[k] / n_acc for k in LOSS_NAMES}}
            row["elapsed_s"] = prior_time + time.perf_counter() - t0
            curve.append(row)
            acc = dict.fromkeys(LOSS_NAMES, 0.0)
            n_acc = 0
        if progress is not None:
            progress(done, vals)
        if done % config.checkpoint_every == 0 or done == config.steps:
            checkpoint(done)
    if start >= config.steps:
        checkpoint(start)
    model.eval()
    total = prior_time + time.perf_counter() - t0
    return TrainResult(out, max(start, config.steps), total, tuple(curve))


def training_meta(config: LearnConfig, data: TrainingData, train_time_s: float, step: int) -> dict[str, Any]:
    """Metadata stored in config.json: data, split, robot windows, time and machine."""
    return {
        "steps_done": step,
        "train_time_s": round(train_time_s, 2),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "torch_threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
        "data_dir": data.data_dir,
        "train_clips": len(data.train_clips),
        "heldout_clips": list(data.heldout_clips),
        "human_windows": len(data.human),
        "robot_windows": len(data.robot),
        "robot_windows_source": data.robot_source,
        "robot_lengths_m": [round(float(v), 5) for v in data.robot_lengths_m],
    }
