"""The published evaluation protocol on held-out clips (mean per-joint Euclidean distance, mm).

Rows: position copy, rotation copy and each learned model. Columns:
- reconstruction (train / held-out): dec(enc(x_A), l_A) against x_A, on synthetic bodies A;
- retargeting to other bodies (held-out): dec(enc(x_A), l_B) against the paired ground truth on
  another subject's body B (its bone lengths, rescaled per bone), and on the robot's body.
The paired ground truth is made by rotation copy: A's bone directions laid on B's bone lengths,
the root channel (velocity and height, in body scales) kept. Rotation copy is therefore exact by
construction (0 mm) and the retargeting columns measure how close a method comes to it; they cannot
show a method beating rotation copy. Errors are in metres of the body compared, over all 18 joints
(root included, its horizontal path integrated from its velocity from the window's first frame).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from wbr.learn.dataset import WindowSet, make_windows, sample_bodies
from wbr.learn.features import body_scale_m, features_from_positions, world_from_x
from wbr.learn.model import Retargeter, compose, compose_one


@dataclass(frozen=True)
class ProtocolRow:
    """One method's errors (mm); ``None`` where the method has no such step."""

    method: str
    reconstruction_train_mm: float
    reconstruction_heldout_mm: float
    retarget_bodies_mm: float
    retarget_robot_mm: float


@dataclass(frozen=True)
class ProtocolTable:
    """The protocol table and what it was computed on."""

    rows: tuple[ProtocolRow, ...]
    pose_rows: tuple[ProtocolRow, ...]
    train_windows: int
    heldout_windows: int
    heldout_clips: tuple[str, ...]
    robot: str
    window: int

    def to_markdown(self) -> str:
        """The table as GitHub markdown, with a line saying what it was computed on."""
        lines = [
            ("| method | reconstruction (train) | reconstruction (held-out) | retargeting to other bodies "
            f"(held-out) | retargeting to {self.robot} body (held-out) |"),
            "|---|---|---|---|---|",
        ]
        for r in self.rows:
            lines.append(
                f"| {r.method} | {r.reconstruction_train_mm:.1f} | {r.reconstruction_heldout_mm:.1f} | "
                f"{r.retarget_bodies_mm:.1f} | {r.retarget_robot_mm:.1f} |"
            )
        lines.append("")
        lines.append(
            f"Mean per-joint Euclidean distance (mm), all 18 joints, root included; {self.train_windows} "
            f"training and {self.heldout_windows} held-out windows of {self.window} frames (half-overlapping) "
            f"(held-out clips: {', '.join(self.heldout_clips)}). Paired ground truth = rotation copy "
            "onto the target body, so rotation copy is 0 by construction."
        )
        lines += ["", ("Same windows, root-relative pose only (the part `wbr solve` takes from the network; it places "
                  "the root like rotation copy):"), "", *lines[:2]]
        for r in self.pose_rows:
            lines.append(
                f"| {r.method} | {r.reconstruction_train_mm:.1f} | {r.reconstruction_heldout_mm:.1f} | "
                f"{r.retarget_bodies_mm:.1f} | {r.retarget_robot_mm:.1f} |"
            )
        return "\n".join(lines)


def eval_windows(positions: Mapping[str, NDArray[np.float64]], window: int, fps: float) -> WindowSet:
    """Windows of every clip long enough, half-overlapping (stride window / 2)."""
    feats = [features_from_positions(p, fps) for p in positions.values() if len(p) >= window]
    return make_windows(feats, window, max(window // 2, 1))


def _world(
    x: NDArray[np.float64], yaw: NDArray[np.float32], h: NDArray[np.float64], fps: float, mode: str
) -> NDArray[np.float64]:
    """Positions (metres) compared by the protocol.

    ``mode`` "world": all joints, the root path integrated (the protocol); "pose": root-relative joints
    only, the part ``wbr solve`` takes from the network (it places the root like rotation copy).
    """
    if mode == "pose":
        rel = np.array(x, dtype=np.float64, copy=True)
        rel[:, :, 0] = 0.0
        return rel * h[:, None, None, None]
    return np.stack([world_from_x(x[i], yaw[i], float(h[i]), fps) for i in range(len(x))])


def _mpjpe_mm(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(np.mean(np.linalg.norm(a - b, axis=-1)) * 1000.0)


@torch.no_grad()
def _run(model: Retargeter, x: torch.Tensor, lengths: torch.Tensor, chunk: int = 32) -> NDArray[np.float64]:
    out = [model.translate(x[i : i + chunk], lengths[i : i + chunk]) for i in range(0, len(x), chunk)]
    return torch.cat(out).double().numpy()


@dataclass(frozen=True)
class _Case:
    x_src: torch.Tensor
    l_src: torch.Tensor
    h_src: NDArray[np.float64]
    yaw: NDArray[np.float32]


def _case(windows: WindowSet, lengths_m: NDArray[np.float64]) -> _Case:
    h = body_scale_m(lengths_m)
    l_t = torch.as_tensor(lengths_m / h[:, None], dtype=torch.float32)
    x = compose(torch.as_tensor(windows.directions), l_t, torch.as_tensor(windows.root))
    return _Case(x, l_t, h, windows.yaw)


def _retarget_errors(
    case: _Case,
    windows: WindowSet,
    target_m: NDArray[np.float64],
    models: Mapping[str, Retargeter],
    fps: float,
    mode: str,
) -> dict[str, float]:
    gt_case = _case(windows, target_m)
    gt = _world(gt_case.x_src.double().numpy(), windows.yaw, gt_case.h_src, fps, mode)
    src = _world(case.x_src.double().numpy(), windows.yaw, case.h_src, fps, mode)
    errs = {"position copy": _mpjpe_mm(src, gt), "rotation copy": _mpjpe_mm(gt, gt)}
    for name, model in models.items():
        pred = _run(model, case.x_src, gt_case.l_src)
        errs[name] = _mpjpe_mm(_world(pred, windows.yaw, gt_case.h_src, fps, mode), gt)
    return errs


def _reconstruction_errors(
    case: _Case, models: Mapping[str, Retargeter], fps: float, mode: str
) -> dict[str, float]:
    ref = _world(case.x_src.double().numpy(), case.yaw, case.h_src, fps, mode)
    errs = {"position copy": 0.0, "rotation copy": 0.0}
    for name, model in models.items():
        pred = _run(model, case.x_src, case.l_src)
        errs[name] = _mpjpe_mm(_world(pred, case.yaw, case.h_src, fps, mode), ref)
    return errs


def protocol_table(
    models: Mapping[str, Retargeter],
    train_positions: Mapping[str, NDArray[np.float64]],
    heldout_positions: Mapping[str, NDArray[np.float64]],
    robot_lengths_m: NDArray[np.float64],
    robot: str,
    *,
    window: int = 64,
    fps: float = 30.0,
    bone_scale: tuple[float, float] = (0.8, 1.2),
    max_train_windows: int = 64,
    seed: int = 1234,
) -> ProtocolTable:
    """Compute the protocol table.

    Args:
        models: method name -> model (e.g. {"CycleGAN": ..., "UNIT": ...}).
        train_positions: training clips (name -> (T, 18, 3) canonical positions, metres, at ``fps``).
        heldout_positions: held-out clips, never used in training.
        robot_lengths_m: (17,) robot bone lengths (metres).
        robot: robot name (for the column title).
        window: window length (frames).
        fps: frame rate.
        bone_scale: per-bone scale range of the synthetic bodies.
        max_train_windows: training windows evaluated (evenly spaced subset).
        seed: seed of the evaluation bodies.
    """
    train_w = eval_windows(train_positions, window, fps)
    if len(train_w) > max_train_windows:
        keep = np.linspace(0, len(train_w) - 1, max_train_windows).round().astype(int)
        train_w = WindowSet(*(getattr(train_w, f)[keep] for f in (
            "directions", "root", "lengths_m", "yaw", "clip_index", "start")))
    held_w = eval_windows(heldout_positions, window, fps)
    tables = {
        mode: _rows(models, train_w, held_w, robot_lengths_m, bone_scale, fps, seed, mode)
        for mode in ("world", "pose")
    }
    return ProtocolTable(tables["world"], tables["pose"], len(train_w), len(held_w), tuple(heldout_positions), robot,
                         window)


def _rows(
    models: Mapping[str, Retargeter],
    train_w: WindowSet,
    held_w: WindowSet,
    robot_lengths_m: NDArray[np.float64],
    bone_scale: tuple[float, float],
    fps: float,
    seed: int,
    mode: str,
) -> tuple[ProtocolRow, ...]:
    rng = np.random.default_rng(seed)
    train_case = _case(train_w, sample_bodies(rng, train_w.lengths_m, bone_scale))
    rec_train = _reconstruction_errors(train_case, models, fps, mode)
    held_case = _case(held_w, sample_bodies(rng, held_w.lengths_m, bone_scale))
    rec_held = _reconstruction_errors(held_case, models, fps, mode)
    # other bodies: the body of another subject's window (all training windows' subjects), rescaled
    pool = np.unique(np.round(train_w.lengths_m, 5), axis=0)
    other = sample_bodies(rng, pool[rng.integers(0, len(pool), size=len(held_w))], bone_scale)
    ret_bodies = _retarget_errors(held_case, held_w, other, models, fps, mode)
    ret_robot = _retarget_errors(held_case, held_w, np.tile(robot_lengths_m, (len(held_w), 1)), models, fps, mode)
    return tuple(
        ProtocolRow(name, rec_train[name], rec_held[name], ret_bodies[name], ret_robot[name])
        for name in ("position copy", "rotation copy", *models)
    )


#: The corruption presets of ``denoising_table`` (``wbr.corrupt.PRESETS``).
DENOISE_PRESETS: tuple[str, ...] = ("jitter-1cm", "jitter-2.5cm", "missing-5%", "swap", "occlude-arm", "pose-estimator")


@dataclass(frozen=True)
class DenoisingTable:
    """Root-relative pose error (mm) on the robot's body from corrupted held-out windows.

    Attributes:
        errors: method -> preset -> mean per-joint distance (mm) to the clean motion laid on the
            robot's bones (rotation copy of the clean window); "rotation copy" copies the corrupted
            window's bone directions, so its error is what the corruption costs a copying prior.
        presets: the presets (columns).
        windows: held-out windows evaluated.
        robot: robot name.
    """

    errors: dict[str, dict[str, float]]
    presets: tuple[str, ...]
    windows: int
    robot: str

    def to_markdown(self) -> str:
        """The table as GitHub markdown, lower is better, best of each column in bold."""
        head = "| method | " + " | ".join(self.presets) + " |"
        lines = [head, "|---|" + "---:|" * len(self.presets)]
        best = {p: min(e[p] for e in self.errors.values()) for p in self.presets}
        for name, errs in self.errors.items():
            cells = [f"**{errs[p]:.1f}**" if errs[p] == best[p] else f"{errs[p]:.1f}" for p in self.presets]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines += ["", (f"Root-relative mean per-joint distance (mm) on the {self.robot} body to the clean motion "
                       f"laid on it, {self.windows} held-out windows, each corrupted with the preset (seed = the "
                       "window's index, `wbr.corrupt`); clean clip on the clean row.")]
        return "\n".join(lines)


def denoising_table(
    models: Mapping[str, Retargeter],
    heldout_positions: Mapping[str, NDArray[np.float64]],
    robot_lengths_m: NDArray[np.float64],
    robot: str,
    *,
    window: int = 64,
    fps: float = 30.0,
    presets: tuple[str, ...] = DENOISE_PRESETS,
) -> DenoisingTable:
    """What each method makes of corrupted held-out windows, against the clean motion (see ``DenoisingTable``)."""
    # Imported here: the corruption module is needed by this table only.
    from wbr.corrupt import corrupt_positions, get_preset

    clips = [np.asarray(p, dtype=np.float64) for p in heldout_positions.values() if len(p) >= window]
    spans = [(c, s) for c in range(len(clips)) for s in range(0, len(clips[c]) - window + 1, max(window // 2, 1))]
    h_b = float(body_scale_m(robot_lengths_m))
    l_b = robot_lengths_m / h_b
    errors: dict[str, dict[str, float]] = {"rotation copy": {}, **{name: {} for name in models}}
    for preset in ("clean", *presets):
        x_in, gt, copy = [], [], []
        for k, (c, s) in enumerate(spans):
            clean = clips[c][s : s + window]
            seen = clean if preset == "clean" else corrupt_positions(clean, get_preset(preset, seed=k))[0]
            f_in = features_from_positions(seen, fps)
            f_gt = features_from_positions(clean, fps, yaw=f_in.yaw)
            x_in.append(compose_one(f_in.directions, f_in.lengths_m / body_scale_m(f_in.lengths_m), f_in.root))
            gt.append(compose_one(f_gt.directions, l_b, f_in.root))
            copy.append(compose_one(f_in.directions, l_b, f_in.root))
        x = torch.cat(x_in)
        lb = torch.as_tensor(l_b, dtype=torch.float32)[None].expand(len(x), -1).contiguous()
        h = np.full(len(x), h_b)
        heading = np.zeros((len(x), window), np.float32)  # root-relative poses: compared in the heading frame
        ref = _world(torch.cat(gt).double().numpy(), heading, h, fps, "pose")
        errors["rotation copy"][preset] = _mpjpe_mm(_world(torch.cat(copy).double().numpy(), heading, h, fps, "pose"), ref)
        for name, model in models.items():
            errors[name][preset] = _mpjpe_mm(_world(_run(model, x, lb), heading, h, fps, "pose"), ref)
    return DenoisingTable(errors, ("clean", *presets), len(spans), robot)
