"""The options a batch solves every clip with: those of ``wbr solve``, one frozen record.

A clip's output is reused on a rerun only when it was made with the same options; the
comparison is on ``SolveOptions.fingerprint()``, the SHA-256 of their canonical JSON.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from wbr.errors import WbrError
from wbr.solve.config import DEFAULT_BALANCE


class BatchOptionsError(WbrError):
    """A batch option has an invalid value or is one the batch does not know."""


@dataclass(frozen=True)
class SolveOptions:
    """How each clip is loaded, solved and written (the ``wbr solve`` options, same names).

    Attributes:
        prior: "ik-only", "rotation-copy" or "learned".
        model_path: learned-prior checkpoint directory (None: the shipped one).
        balance: one of ``wbr.solve.config.BALANCE_MODES``.
        refine: "none", "sqp" or "nlp".
        max_rate: solve at most this many frames per second (Hz) and interpolate; 0: every frame.
        fmt: output format (a key of ``wbr.io.writers.FORMAT_SUFFIXES``, which gives the file's suffix).
        output_fps: resample the written trajectory to this rate (frames per second; None: the clip's).
        skeleton: skeleton preset of the clips (None: detected per clip).
        units: BVH length unit (None: detected per clip).
        clip_fps: frame-rate override (frames per second; None: the file's).
        keep_tpose: keep a BVH calibration T-pose in frame 0.
        resample: resample each clip to this frame rate (frames per second) before solving.
        body_model: body-model directory for AMASS/SMPL clips (None: $WBR_BODY_MODELS).
        gender: body-model gender of AMASS/SMPL clips (None: the file's).
        up_axis: axis convention of AMASS/SMPL or keypoint clips (None: the layout's default).
        min_confidence: keypoint samples less confident than this are filled over time.
        solver_config: the per-frame solver's configuration as TOML text (``wbr.config.to_toml`` of a
            ``SolverConfig``; from ``--config`` and ``--balance``), or None for ``balance``'s defaults.
            Its text, not a path, so that a changed file re-solves the clips on a rerun.
    """

    prior: str = "rotation-copy"
    model_path: str | None = None
    balance: str = DEFAULT_BALANCE
    refine: str = "sqp"
    max_rate: float = 0.0
    fmt: str = "npz"
    output_fps: float | None = None
    skeleton: str | None = None
    units: str | None = None
    clip_fps: float | None = None
    keep_tpose: bool = False
    resample: float | None = None
    body_model: str | None = None
    gender: str | None = None
    up_axis: str | None = None
    min_confidence: float = 0.3
    solver_config: str | None = None

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any]) -> SolveOptions:
        """Options from the keyword arguments of the shared CLI decorator (``wbr.cli.common.solve_options``).

        Raises:
            BatchOptionsError: an option this record does not hold (a ``wbr solve`` option the batch
                would otherwise silently ignore).
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise BatchOptionsError(
                f"wbr batch does not support the solve option(s) {unknown} yet (known: {sorted(names)})"
            )
        values = dict(kwargs)
        for key in ("max_rate", "clip_fps", "resample", "output_fps", "min_confidence"):
            if values.get(key) is not None:
                values[key] = float(values[key])
        return cls(**values)

    def as_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict (the manifest's ``options`` field)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SolveOptions:
        """Inverse of ``as_dict``."""
        return cls.from_kwargs(data)

    def fingerprint(self) -> str:
        """SHA-256 (hex) of the options' canonical JSON: equal exactly when every option is equal."""
        text = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()
