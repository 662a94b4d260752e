"""Save and load learned-prior models: a tensor-only state dict plus a JSON config, validated.

A model directory holds ``config.json`` (format tag, the ``LearnConfig``, the robot's normalised
bone lengths, the SHA-256 of the weights, metadata) and ``model.pt`` (a state dict of tensors, read
with ``torch.load(weights_only=True)``; no arbitrary object is ever unpickled). A file that is not
such a checkpoint, or whose weights do not match the config, raises ``CheckpointError``.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from wbr import __version__
from wbr.errors import CheckpointError
from wbr.io.atomic import atomic_open
from wbr.learn.config import LearnConfig
from wbr.learn.features import REPRESENTATION_VERSION
from wbr.learn.model import Retargeter, create_model

log = logging.getLogger(__name__)

FORMAT = "wbr-learned-prior"
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.pt"
TRAIN_STATE_FILE = "train_state.pt"


@dataclass(frozen=True)
class LoadedModel:
    """A loaded checkpoint.

    Attributes:
        model: the networks, in eval mode.
        config: the training configuration.
        target_lengths: (17,) the target robot's bone lengths divided by its body scale.
        directory: where it was loaded from.
        meta: the remaining metadata of config.json (data, split, training time, ...).
    """

    model: Retargeter
    config: LearnConfig
    target_lengths: tuple[float, ...]
    directory: Path
    meta: dict[str, Any] = field(default_factory=dict)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def save_model(
    directory: str | Path,
    model: Retargeter,
    target_lengths: tuple[float, ...],
    meta: dict[str, Any] | None = None,
) -> Path:
    """Write ``model.pt`` and ``config.json`` into ``directory`` (created); returns the directory."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, buf)
    weights = buf.getvalue()
    with atomic_open(directory / WEIGHTS_FILE, "wb") as fh:
        fh.write(weights)
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "representation_version": REPRESENTATION_VERSION,
        "wbr_version": __version__,
        "config": model.config.to_dict(),
        "target_lengths": [float(v) for v in target_lengths],
        "weights": WEIGHTS_FILE,
        "weights_sha256": _sha256(weights),
        "meta": meta or {},
    }
    with atomic_open(directory / CONFIG_FILE, "w") as fh:
        fh.write(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return directory


def resolve_model_dir(path: str | Path) -> Path:
    """The model directory of a path naming the directory, its config.json or its model.pt."""
    path = Path(path)
    if path.is_file() and path.name in (CONFIG_FILE, WEIGHTS_FILE):
        return path.parent
    if path.is_dir():
        return path
    raise CheckpointError(f"{path}: no learned-prior model here (expected a directory with {CONFIG_FILE})")


def read_config(directory: Path) -> dict[str, Any]:
    """The validated config.json document of a model directory."""
    cfg_path = directory / CONFIG_FILE
    if not cfg_path.is_file():
        raise CheckpointError(f"{directory}: missing {CONFIG_FILE}; not a wbr learned-prior checkpoint")
    try:
        doc = json.loads(cfg_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{cfg_path}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise CheckpointError(f"{cfg_path}: field 'format' expected {FORMAT!r}, found {found!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{cfg_path}: field 'format_version' expected {FORMAT_VERSION}, found {doc.get('format_version')!r}"
        )
    if doc.get("representation_version") != REPRESENTATION_VERSION:
        raise CheckpointError(
            f"{cfg_path}: field 'representation_version' expected {REPRESENTATION_VERSION}, "
            f"found {doc.get('representation_version')!r}"
        )
    lengths = doc.get("target_lengths")
    if not isinstance(lengths, list) or len(lengths) != 17 or not all(isinstance(v, int | float) for v in lengths):
        raise CheckpointError(f"{cfg_path}: field 'target_lengths' expected 17 numbers, found {lengths!r}")
    if not isinstance(doc.get("config"), dict):
        raise CheckpointError(f"{cfg_path}: field 'config' expected an object, found {doc.get('config')!r}")
    return doc


def load_state_dict_file(path: Path, expected_sha256: str | None = None) -> dict[str, torch.Tensor]:
    """A tensor-only state dict read with ``torch.load(weights_only=True)``; anything else raises."""
    if not path.is_file():
        raise CheckpointError(f"{path}: weights file missing")
    data = path.read_bytes()
    if expected_sha256 is not None and _sha256(data) != expected_sha256:
        raise CheckpointError(f"{path}: SHA-256 does not match config.json (file corrupt or replaced)")
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises pickle/zip/runtime errors for foreign or corrupt files
        raise CheckpointError(f"{path}: not a tensor-only torch state dict ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(f"{path}: expected a dict of name -> tensor, found {type(state).__name__}")
    return state


def load_model(path: str | Path) -> LoadedModel:
    """Load and validate a model directory (or its config.json / model.pt path)."""
    directory = resolve_model_dir(path)
    doc = read_config(directory)
    config = LearnConfig.from_dict(doc["config"], where=str(directory / CONFIG_FILE))
    state = load_state_dict_file(directory / WEIGHTS_FILE, doc.get("weights_sha256"))
    model = create_model(config)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{directory / WEIGHTS_FILE}: weights do not match the config: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}, wrong shape {wrong[:5]}"
        )
    model.load_state_dict(state)
    model.eval()
    return LoadedModel(model, config, tuple(float(v) for v in doc["target_lengths"]), directory, doc.get("meta", {}))


def save_train_state(directory: Path, step: int, optimizers: dict[str, torch.optim.Optimizer]) -> None:
    """Write the optimiser states and step for ``--resume`` (tensors and numbers only)."""
    state: dict[str, Any] = {"step": torch.tensor(step)}
    for name, opt in optimizers.items():
        state[name] = opt.state_dict()
    buf = io.BytesIO()
    torch.save(state, buf)
    with atomic_open(directory / TRAIN_STATE_FILE, "wb") as fh:
        fh.write(buf.getvalue())


def load_train_state(directory: Path) -> dict[str, Any]:
    """The training state written by ``save_train_state`` (``weights_only=True``)."""
    path = directory / TRAIN_STATE_FILE
    if not path.is_file():
        raise CheckpointError(f"{path}: no training state to resume from")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path}: unreadable training state ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, dict) or "step" not in state:
        raise CheckpointError(f"{path}: expected a dict with 'step', found {type(state).__name__}")
    return state
