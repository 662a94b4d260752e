"""Model cards: a markdown page beside each model (data and licence, split, losses, training, evaluation)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from wbr.io.atomic import atomic_open
from wbr.learn.checkpoint import CONFIG_FILE, WEIGHTS_FILE, LoadedModel
from wbr.learn.model import model_size

CARD_FILE = "card.md"
#: Optional markdown beside the model: the human -> robot comparison through the whole-body solver.
SOLVER_EVAL_FILE = "solver_eval.md"
#: Optional markdown beside the model: the ablations its configuration was chosen by.
ABLATIONS_FILE = "ablations.md"

CMU_ACK = (
    "The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with "
    "funding from NSF EIA-0196217. BVH conversions by Bruce Hahne (cgspeed.com)."
)


#: Licence of each robot model's package in example-robot-data (its README's ``license:`` line).
ROBOT_LICENCES: dict[str, str] = {"talos": "talos_data, Apache-2.0", "g1": "g1_description, BSD-3-Clause"}


def cpu_name() -> str:
    """The CPU model name (from /proc/cpuinfo where available)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def _losses_text(loaded: LoadedModel) -> str:
    c = loaded.config
    common = (
        "Least-squares GAN, one discriminator D(x, l) conditioned on the bone lengths, trained in both "
        "directions (human bodies -> robot and robot -> human bodies, so every body is a source): "
        "L_D = 1/2 E[(D(x_real, l) - 1)^2] + 1/2 E[D(f(x), l)^2] with real samples taken from the data "
        f"only; generator term 1/2 E[(D(f(x), l) - 1)^2] (weight {c.lambda_adv:g})."
    )
    if c.method == "unit":
        return common + (
            f" UNIT: reconstruction |x_A - dec(z_A, l_A)|^2 (weight {c.lambda_rec:g}) with z_A = mu_A + "
            f"{c.latent_noise:g} * eps sampled by the reparameterisation trick (a real VAE with the fixed "
            f"posterior variance of UNIT, Liu et al. 2017), its KL term 1/2 |mu|^2 (weight {c.lambda_kl:g}), "
            f"and the latent cycle |enc(x_A) - enc(f_AB(x_A))|^2 (weight {c.lambda_latent_cycle:g}), "
            "each in both directions."
        )
    return common + (
        f" CycleGAN: cycle |x_A - f_BA(f_AB(x_A))|^2 (weight {c.lambda_cycle:g}), both directions; no "
        "direct reconstruction term."
    )


def _denoise_text(c: Any) -> str:
    a = c.augment
    return (
        f"Denoising: the encoder reads {a.corrupt_fraction:.0%} of the human windows corrupted as a video pose "
        f"estimator would (`wbr.corrupt`, parameters drawn per window: jitter sigma ~ U(0, {a.jitter_max_m * 100:g} cm), "
        f"lost joint-frames ~ U(0, {a.missing_max:.0%}) held at their last estimate, one left/right arm swap of "
        f"2-{a.swap_frames_max} frames with probability {a.swap_prob:g}, one arm occluded for 5-"
        f"{a.occlusion_frames_max} frames with probability {a.occlusion_prob:g}); the reconstruction target and "
        "the discriminator's real samples are the clean window. No evaluation clip or seed is used in training."
    )


def render_card(loaded: LoadedModel, table_md: str, extra: str = "") -> str:
    """The card text of one model."""
    c, m = loaded.config, loaded.meta
    size = model_size(loaded.model)
    weights_kb = (loaded.directory / WEIGHTS_FILE).stat().st_size / 1024
    split_path = loaded.directory / "split.json"
    split = json.loads(split_path.read_text()) if split_path.is_file() else {}
    method = {"unit": "UNIT", "cyclegan": "CycleGAN"}[c.method]
    lines = [
        f"# {c.robot} {method} learned prior",
        "",
        (f"Model directory `{loaded.directory.name}`: `{WEIGHTS_FILE}` (tensor-only state dict, "
        f"{weights_kb:.0f} KiB, loaded with `torch.load(weights_only=True)`), `{CONFIG_FILE}` (config, "
        "robot bone lengths, SHA-256 of the weights), `split.json`, `training.csv`, `training.png`."),
        "Use: `wbr solve clip.npz --robot " + c.robot + " --prior learned --model models/"
        + loaded.directory.name + "`.",
        "",
        "## Design",
        ("Annabi, Ma, Nguyen, *Unsupervised Motion Retargeting for Human-Robot Imitation*, HRI '24 Companion "
        "(see docs/learned-prior.md). Encoder: three directed graph convolutions (self, children, parent "
        "weights) interleaved with temporal convolutions (kernel 3, stride 2); it never sees bone lengths. "
        "Decoder: three steps of x2 nearest upsampling, temporal convolution (kernel 3, stride 1) and a "
        "two-stage edge/node graph convolution with the target bone lengths l_B as edge features; linear "
        "output layer. Discriminator: like the encoder with the two-stage convolutions (sees l), then a "
        "dense layer on the time-averaged features."),
        (f"Channels {list(c.channels)}; hidden activation `{c.activation}`. The published sigmoid was tried "
        "first: with nine stacked sigmoid layers the decoder output stopped depending on the latent "
        "within 40 steps (identical reconstruction and cycle losses for UNIT and CycleGAN, the "
        "discriminator stuck at 0.5 on every input), so hidden layers use leaky ReLU (slope 0.2); all "
        "output layers stay linear."),
        *([("**Residual decoder** (`residual = true`): the input's unit bone directions and root channel are "
            "added to the output layer's before the directions are normalised, so an untrained network is "
            "rotation copy of its input and training learns what to change: the noise of a corrupted input "
            "(see Losses), and what the discriminator asks to look like the other domain. The latent still "
            "carries the temporal context (8 frames per latent step, 64-frame receptive field) the "
            "correction is computed from.")] if c.residual else []),
        f"Parameters: encoder {size.encoder}, decoder {size.decoder}, discriminator {size.discriminator}.",
        "",
        ("**Representation.** Canonical 18 joints at 30 fps, windows of 64 frames for training (any length "
        "multiple of 8 at inference, the clip is padded and cropped). Per frame: the 17 bone directions "
        "in the heading frame (yaw from the hip and shoulder lines; from the hips alone on a frame whose "
        "shoulder line points against them, a left/right arm swap), root-relative joint positions divided by the "
        "body scale h = leg length + pelvis-spine-neck-head chain (the same size measure as the ik-only "
        "prior), and the root channel on the root node: horizontal root velocity in the heading frame "
        "(h/s) and root height (h). Bone lengths l (17) divided by h. The decoder outputs, for each "
        "non-root joint, the direction of its parent bone; it is normalised, multiplied by l_B and "
        "accumulated along the kinematic tree, so the output bone lengths equal l_B exactly (tested). "
        "In `wbr solve` the root is placed like rotation copy places it (human root position times the "
        "robot/human leg-length ratio) and the pose is turned back to the human's heading."),
        "",
        "## Data and licence",
        (f"Human domain: CMU Graphics Lab Motion Capture Database clips in `{m.get('data_dir', '?')}` "
        f"({m.get('train_clips', '?')} training clips, {m.get('human_windows', '?')} windows of {c.window} "
        f"frames, stride {c.window // 8}), resampled to 30 fps. Many bodies: every batch draws a new "
        f"body per window, each bone of the subject's skeleton scaled by U{tuple(c.bone_scale)} (left and "
        "right bones by the same factor). CMU terms: free for research; may be included in products, not "
        f"resold. {CMU_ACK} No Bandai-Namco data was used."),
        *([("Augmentation: each human window is mirrored left/right with probability 1/2 (heading needs "
            "none: the representation is in the heading frame).")] if c.augment.mirror else []),
        (f"Robot domain: {m.get('robot_windows', '?')} windows of keypoints the robot reached "
        f"(`{m.get('robot_windows_source', '?')}`: "
        + ("the default pipeline, i.e. `wbr solve --prior rotation-copy` with the default balance and "
           "refinement, run on the training clips: motion that holds every kinematic hard constraint and "
           "follows the centroidal plan" if "refine=" in str(m.get("robot_windows_source", "")) else
           "the whole-body solver run on the training clips with the rotation-copy prior")
        + f"), on the robot's bone lengths from its nominal pose. The robot model ({c.robot}) comes from "
        f"example-robot-data ({ROBOT_LICENCES.get(c.robot, 'see its package')}); the weights derive from the "
        "CMU clips and from the robot's motion the solver made of them, nothing else."),
        (f"Split by clip, seed {split.get('seed', c.seed)}, held-out fraction {c.heldout_fraction:g}; held-out "
        f"clips (never used in training): {', '.join(split.get('heldout', m.get('heldout_clips', [])))}."),
        "",
        "## Losses and weights",
        _losses_text(loaded),
        *([_denoise_text(c)] if c.augment.corrupts else []),
        (f"Adam, lr {c.lr:g}"
        + (f" on a cosine schedule down to {c.lr * c.lr_final:g} at the last step" if c.lr_schedule == "cosine" else "")
        + f", betas (0.5, 0.999), batch {c.batch_size} windows per domain, {c.steps} steps, "
        f"seed {c.seed} (every draw derived from the seed and the step: repeatable, resumable)."),
        "",
        "## Training",
        f"{m.get('steps_done', '?')} steps in {float(m.get('train_time_s', 0.0)) / 60:.1f} min wall time"
        + (f" ({float(m['cpu_time_s']) / 60:.1f} min of CPU time)" if "cpu_time_s" in m else "")
        + " on "
        f"{cpu_name()}, {m.get('torch_threads', '?')} torch thread(s), torch {m.get('torch_version', '?')} "
        "(wall time; the machine may have been shared with other jobs). Curves: `training.csv`, `training.png`.",
        "",
        "## Evaluation (published protocol, held-out clips)",
        table_md,
        "",
        ("Position copy and rotation copy do not reconstruct (0 by definition). The paired ground truth is "
        "rotation copy onto the target body, which is exact on a shared skeleton: this column can show how "
        "close a learned model comes to rotation copy, never that it beats it (unlike the paper's Mixamo "
        "ground truth, where rotation copy was 79 mm off). Feasibility on the robot is judged through the "
        "whole-body solver instead (`wbr eval`)."),
    ]
    if extra:
        lines += ["", extra]
    for name in (SOLVER_EVAL_FILE, ABLATIONS_FILE):
        path = loaded.directory / name
        if path.is_file():
            lines += ["", path.read_text().rstrip()]
    return "\n".join(lines) + "\n"


def write_card(loaded: LoadedModel, table_md: str, extra: str = "") -> Path:
    """Write ``card.md`` into the model directory."""
    path = loaded.directory / CARD_FILE
    with atomic_open(path, "w") as fh:
        fh.write(render_card(loaded, table_md, extra))
    return path


def meta_of(loaded: LoadedModel) -> dict[str, Any]:
    """The metadata stored with a model."""
    return dict(loaded.meta)
