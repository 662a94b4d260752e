"""Save a frame's problem and solve it again: the configuration, the frame input, the robot's
state and every component's state (``Component.export_state``) at the frame's start, as an npz
(no pickle), and ``replay`` that rebuilds a solver in that state and re-solves the frame.

``FrameSolver(..., dump_dir=DIR)`` (or the environment variable ``WBR_FRAME_DUMP_DIR``) writes
``DIR/frame_<t>.npz`` for every frame that needed a relaxation or was held. The replay is exact:
the same placo calls in the same order, so it reaches the same configuration to the last bit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.config import from_toml, to_toml
from wbr.errors import SolverError
from wbr.io.atomic import atomic_open
from wbr.solve.component import ComponentState, FrameInput
from wbr.solve.config import SolverConfig
from wbr.types import Relaxation

#: Environment variable naming a directory for frame dumps (``FrameSolver`` reads it).
DUMP_DIR_ENV = "WBR_FRAME_DUMP_DIR"

_FORMAT = 1


@dataclass(frozen=True)
class FrameStart:
    """Everything a frame's solve depends on, at the frame's start.

    Attributes:
        robot: robot name (``load_robot``).
        config: the solver's options.
        fps: the clip's frame rate.
        weights: (K,) the prior's per-keypoint weights.
        frame: the frame input.
        q, qd: (nq,), (nv,) the robot's configuration and velocity.
        k_next: sub-steps predicted for the frame.
        names: per stacked component, its name (checked on replay).
        states: per stacked component, its ``export_state``.
    """

    robot: str
    config: SolverConfig
    fps: float
    weights: NDArray[np.float64]
    frame: FrameInput
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    k_next: int
    names: tuple[str, ...]
    states: tuple[ComponentState, ...]


@dataclass(frozen=True)
class FrameResult:
    """What solving a frame gave: the configuration (nq,) and the frame's reports."""

    q: NDArray[np.float64]
    relaxations: tuple[Relaxation, ...]


def save_frame(path: str | os.PathLike[str], start: FrameStart, result: FrameResult) -> Path:
    """Write a frame's problem and the result it gave as ``.npz`` (atomically)."""
    arrays: dict[str, Any] = {
        "format": np.array(_FORMAT),
        "robot": np.array(start.robot),
        "config_toml": np.array(to_toml(start.config)),
        "fps": np.array(start.fps),
        "weights": np.asarray(start.weights, dtype=float),
        "frame_index": np.array(start.frame.index),
        "frame_targets": np.asarray(start.frame.targets, dtype=float),
        "frame_contacts": np.asarray(start.frame.contacts, dtype=bool),
        "q": np.asarray(start.q, dtype=float),
        "qd": np.asarray(start.qd, dtype=float),
        "k_next": np.array(start.k_next),
        "names": np.array(start.names, dtype=str),
        "result_q": np.asarray(result.q, dtype=float),
        "result_frames": np.array([r.frame for r in result.relaxations], dtype=np.int64),
        "result_constraints": np.array([r.constraint for r in result.relaxations], dtype=str),
    }
    for i, state in enumerate(start.states):
        for key, value in state.items():
            arrays[f"c{i}.{key}"] = np.asarray(value)
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)


def load_frame(path: str | os.PathLike[str]) -> tuple[FrameStart, FrameResult]:
    """Read a ``save_frame`` file.

    Raises:
        SolverError: not a frame dump (missing keys or another format).
    """
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as d:
            if "format" not in d.files or int(d["format"]) != _FORMAT:
                raise SolverError(f"{where}: not a wbr frame dump (format {_FORMAT})")
            names = tuple(str(n) for n in d["names"])
            states: list[ComponentState] = [{} for _ in names]
            for key in d.files:
                if key.startswith("c") and "." in key:
                    index, name = key[1:].split(".", 1)
                    states[int(index)][name] = np.array(d[key])
            start = FrameStart(
                robot=str(d["robot"]),
                config=from_toml(SolverConfig, str(d["config_toml"]), where),
                fps=float(d["fps"]),
                weights=np.array(d["weights"], dtype=float),
                frame=FrameInput(int(d["frame_index"]), np.array(d["frame_targets"], dtype=float), np.array(d["frame_contacts"], dtype=bool), float(d["fps"])),
                q=np.array(d["q"], dtype=float),
                qd=np.array(d["qd"], dtype=float),
                k_next=int(d["k_next"]),
                names=names,
                states=tuple(states),
            )
            result = FrameResult(
                np.array(d["result_q"], dtype=float),
                tuple(Relaxation(int(f), str(c)) for f, c in zip(d["result_frames"], d["result_constraints"])),
            )
    except (OSError, KeyError, ValueError) as exc:
        raise SolverError(f"{where}: not a readable frame dump ({exc})") from exc
    return start, result


def replay(path: str | os.PathLike[str]) -> tuple[FrameResult, FrameResult]:
    """Rebuild the solver of a ``save_frame`` file in its state and solve the frame again.

    Returns:
        ``(replayed, recorded)``: what the replay gave and what the original solve gave.
    """
    from wbr.robot.model import load_robot
    from wbr.solve.frame_solver import FrameSolver

    start, recorded = load_frame(path)
    solver = FrameSolver(load_robot(start.robot), start.config)
    return solver.solve_frame(start), recorded
