"""The learned prior's network alone: frames per second on one clip at a time and on a batch of windows.

``wbr bench --priors learned`` measures, per robot, the network inference that the pipeline's
"prior" stage contains (that stage also maps the skeleton and detects contacts): each clip through
``wbr.priors.learned.retarget_positions`` (resampling, features, the network, placement), one clip
per call as ``wbr solve`` runs it; and every clip cut into windows of the model's training length,
all windows in one network call, as a batch pipeline over many clips would run it. The checkpoint
is loaded before timing (the load is reported apart).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wbr.bench.clips import BenchClip


@dataclass(frozen=True)
class PriorRow:
    """The learned prior's network on one robot's shipped model.

    Attributes:
        robot: the robot.
        model: the model directory.
        load_s: loading the checkpoint (s, first load in this process).
        clips: clips timed; ``frames``: their frames in all.
        single_s: the fastest repetition of every clip through ``retarget_positions``, one call per clip (s).
        windows: windows of ``window`` frames in the batch; ``batch_s``: the fastest repetition of one
            network call on all of them (s).
        window: frames per window (the model's training window).
    """

    robot: str
    model: str
    load_s: float
    clips: int
    frames: int
    single_s: float
    windows: int
    window: int
    batch_s: float

    @property
    def single_fps(self) -> float:
        """Clip frames per second, one clip per call."""
        return self.frames / self.single_s if self.single_s > 0 else float("nan")

    @property
    def batch_fps(self) -> float:
        """Window frames per second in one batched call."""
        return self.windows * self.window / self.batch_s if self.batch_s > 0 else float("nan")


def run_prior_network(robot: str, clips: Sequence[BenchClip], repeat: int) -> PriorRow:
    """Time the shipped learned model of ``robot`` on ``clips`` (see the module docstring)."""
    import torch

    from wbr.learn.checkpoint import load_model
    from wbr.learn.features import body_scale_m, features_from_positions
    from wbr.learn.model import compose_one
    from wbr.priors.learned import default_model_path, retarget_positions
    from wbr.robot.kinematics import rest_keypoints
    from wbr.robot.model import load_robot
    from wbr.skeleton import bone_lengths, canonical_positions

    path = default_model_path(robot)
    t0 = time.perf_counter()
    loaded = load_model(path)
    load_s = time.perf_counter() - t0
    rest = rest_keypoints(load_robot(robot))
    model = loaded.model.eval()
    window = loaded.config.window
    positions = [canonical_positions(c.clip, str(c.path)) for c in clips]
    single = []
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        for p, c in zip(positions, clips):
            retarget_positions(model, p, c.clip.fps, rest, loaded.config.fps)
        single.append(time.perf_counter() - t0)
    xs = []
    for p, c in zip(positions, clips):
        f = features_from_positions(p, c.clip.fps)
        l_a = f.lengths_m / body_scale_m(f.lengths_m)
        for s in range(0, len(p) - window + 1, window):
            xs.append(compose_one(f.directions[s : s + window], l_a, f.root[s : s + window]))
    batch_s = float("nan")
    if xs:
        x = torch.cat(xs)
        robot_l = bone_lengths(rest)
        l_b = torch.as_tensor(np.tile(robot_l / body_scale_m(robot_l), (len(x), 1)), dtype=torch.float32)
        times = []
        with torch.no_grad():
            for _ in range(max(repeat, 1)):
                t0 = time.perf_counter()
                model.translate(x, l_b)
                times.append(time.perf_counter() - t0)
        batch_s = min(times)
    return PriorRow(robot, str(path), load_s, len(clips), sum(len(p) for p in positions), min(single), len(xs),
                    window, batch_s)


def prior_table(rows: Sequence[PriorRow]) -> list[str]:
    """Lines of the learned prior's network table."""
    header = (f"{'robot':<8} {'load s':>7} {'clips':>5} {'frames':>7} {'1 clip/call f/s':>15} "
              f"{'windows':>7} {'batch f/s':>10}")
    lines = [header]
    for r in rows:
        lines.append(f"{r.robot:<8} {r.load_s:>7.2f} {r.clips:>5} {r.frames:>7} {r.single_fps:>15.0f} "
                     f"{r.windows:>7} {r.batch_fps:>10.0f}")
    return lines
