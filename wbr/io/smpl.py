"""AMASS and SMPL/SMPL-H/SMPL-X parameter files -> joint positions, with a body model the user supplies.

Parameter files (``.npz``, read without unpickling):

- AMASS SMPL+H (``poses`` (T, 156): root 3, body 63, hands 90; ``trans`` (T, 3); ``betas`` (16,);
  ``gender``; ``mocap_framerate``);
- AMASS SMPL-X (``poses`` (T, 165): root 3, body 63, jaw 3, eyes 6, hands 90, also split into
  ``root_orient``/``pose_body``/...; ``mocap_frame_rate``; ``surface_model_type`` "smplx");
- SMPL (``poses`` (T, 72)), or smplx-style fits (``global_orient`` (T, 3), ``body_pose`` (T, 63|69),
  ``transl``, ``betas``, optional ``fps``/``model_type``).

Joint positions come from the real model through the ``smplx`` package's kinematics
(``smplx.lbs``: shape blend shapes, joint regressor, rigid transforms of the kinematic tree), shape
included: betas up to the model's shape space. Only joints are computed (pose blend shapes and
skinning move vertices, not joints). The first 22 joints, common to SMPL, SMPL-H and SMPL-X, are
mapped to the canonical skeleton by the ``smpl`` preset (spine -> spine3, toe -> foot (the ball of the
foot), shoulder -> shoulder, not collar). AMASS is z up, metres; ``up`` converts other conventions.

Body models are licensed (smpl.is.tue.mpg.de, mano.is.tue.mpg.de, smpl-x.is.tue.mpg.de) and never
shipped or downloaded. The directory comes from ``body_model_dir`` (``--body-model``) or
``$WBR_BODY_MODELS``, in smplx's layout (``smpl/SMPL_NEUTRAL.npz``, ``smplh/SMPLH_MALE.npz``,
``smplx/SMPLX_FEMALE.npz``) or AMASS's (``smplh/male/model.npz``). Model files are read with
``allow_pickle=False``; a ``.pkl`` model goes through the restricted unpickler (numpy, scipy sparse
and plain containers only: SMPL v1.1.0 loads, a chumpy-era file is refused with advice to use the
npz release). torch and smplx are imported only here, when such a file is read.
"""

from __future__ import annotations

import logging
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.errors import ClipFormatError
from wbr.io.keypoints import AXIS_ROTATIONS, SMPL24_JOINTS, SMPL24_PARENTS, UP_AXES
from wbr.io.npz import npz_errors
from wbr.io.safe_pickle import UnsafePickleError, load_data_pickle
from wbr.types import HumanClip

log = logging.getLogger(__name__)

#: Environment variable naming the body-model directory when ``--body-model`` is not given.
BODY_MODEL_ENV = "WBR_BODY_MODELS"
#: Number of joints of each model's kinematic tree (body + hands + face).
MODEL_JOINTS = {"smpl": 24, "smplh": 52, "smplx": 55}
#: Shape coefficients a model's shape space holds (SMPL-X's shapedirs also hold 100 expression ones).
SHAPE_SPACE = {"smpl": 300, "smplh": 300, "smplx": 300}
#: Joints read from the model: the 22 body joints shared by SMPL, SMPL-H and SMPL-X.
BODY_JOINTS = 22
#: Keys of a body-model file the joint computation reads.
MODEL_KEYS = ("v_template", "shapedirs", "J_regressor", "kintree_table")
#: Frames per batch through the kinematics (bounds memory on long clips).
CHUNK = 2048

_POSE_LENGTHS = {72: "smpl", 156: "smplh", 165: "smplx"}


class BodyModelError(ClipFormatError):
    """The body model is missing, in an unreadable format, or does not fit the parameters."""


@dataclass(frozen=True)
class SmplParams:
    """SMPL-family parameters of one clip.

    Attributes:
        model_type: "smpl", "smplh" or "smplx".
        gender: "neutral", "male" or "female".
        betas: (B,) shape coefficients.
        poses: (T, 3 * MODEL_JOINTS[model_type]) axis-angle rotations (radians), root first.
        transl: (T, 3) root translation (metres, file axes).
        fps: frame rate, or None when the file has none.
    """

    model_type: str
    gender: str
    betas: NDArray[np.float64]
    poses: NDArray[np.float64]
    transl: NDArray[np.float64]
    fps: float | None


def is_smpl_npz(files: list[str]) -> bool:
    """True when an npz's keys look like AMASS / SMPL parameters."""
    return ("poses" in files and ("trans" in files or "betas" in files)) or (
        "body_pose" in files and "global_orient" in files
    )


def _text(value: Any) -> str:
    arr = np.asarray(value)
    item = arr.reshape(-1)[0] if arr.size else ""
    return item.decode() if isinstance(item, bytes) else str(item)


def read_smpl_params(path: str | os.PathLike[str], *, gender: str | None = None) -> SmplParams:
    """Read an AMASS / SMPL parameter ``.npz`` (never unpickling).

    Args:
        path: the file.
        gender: override the file's ``gender``.

    Raises:
        ClipFormatError: unreadable file, missing key, wrong shapes.
    """
    where = str(path)
    with npz_errors(where, ClipFormatError, "SMPL/AMASS parameter npz"), np.load(path, allow_pickle=False) as d:
        files = list(d.files)

        def get(key: str) -> NDArray[np.float64]:
            return np.asarray(d[key], dtype=np.float64)

        if "poses" in files:
            poses = get("poses")
            if poses.ndim != 2 or poses.shape[1] not in _POSE_LENGTHS:
                raise ClipFormatError(
                    f"{where}: 'poses' must be (T, 72) SMPL, (T, 156) SMPL+H or (T, 165) SMPL-X, "
                    f"found {poses.shape}"
                )
            model = _POSE_LENGTHS[poses.shape[1]]
        elif "body_pose" in files and "global_orient" in files:
            body, root = get("body_pose"), get("global_orient")
            body = body.reshape(body.shape[0], -1) if body.ndim >= 2 else body
            root = root.reshape(root.shape[0], -1) if root.ndim >= 2 else root
            if body.ndim != 2 or body.shape[1] not in (63, 69) or root.shape != (body.shape[0], 3):
                raise ClipFormatError(
                    f"{where}: 'global_orient' must be (T, 3) and 'body_pose' (T, 63) or (T, 69), "
                    f"found {root.shape} and {body.shape}"
                )
            named = _text(d["model_type"]).lower() if "model_type" in files else ""
            model = "smpl" if body.shape[1] == 69 else (named if named in ("smplh", "smplx") else "smplx")
            poses = np.zeros((body.shape[0], 3 * MODEL_JOINTS[model]))
            poses[:, :3], poses[:, 3 : 3 + body.shape[1]] = root, body
        else:
            raise ClipFormatError(
                f"{where}: no pose parameters: expected 'poses' (AMASS) or 'global_orient' + 'body_pose', "
                f"found {files}"
            )
        if "surface_model_type" in files:
            named = _text(d["surface_model_type"]).lower().replace("+", "").replace("-", "")
            if named in MODEL_JOINTS and 3 * MODEL_JOINTS[named] == poses.shape[1]:
                model = named
        t = poses.shape[0]
        key_t = next((k for k in ("trans", "transl") if k in files), None)
        transl = get(key_t).reshape(t, -1) if key_t else np.zeros((t, 3))
        betas = get("betas").reshape(-1) if "betas" in files else np.zeros(0)
        if betas.size and "betas" in files and np.asarray(d["betas"]).ndim == 2:
            betas = np.asarray(d["betas"], dtype=np.float64)[0]  # one shape per clip
        fps_key = next((k for k in ("mocap_framerate", "mocap_frame_rate", "fps") if k in files), None)
        fps = float(np.asarray(d[fps_key]).reshape(-1)[0]) if fps_key else None
        file_gender = _text(d["gender"]).lower() if "gender" in files else "neutral"
    if poses.shape[0] < 2:
        raise ClipFormatError(f"{where}: 'poses' has {poses.shape[0]} frame(s); a clip needs at least 2 frames")
    if transl.shape != (poses.shape[0], 3):
        raise ClipFormatError(f"{where}: 'trans' must be ({poses.shape[0]}, 3), found {transl.shape}")
    g = (gender or file_gender).lower()
    if g not in ("neutral", "male", "female"):
        raise ClipFormatError(f"{where}: gender '{g}' is not neutral, male or female (override with --gender)")
    for key, arr in (("poses", poses), ("trans", transl), ("betas", betas)):
        if not np.all(np.isfinite(arr)):
            t_bad = int(np.argwhere(~np.isfinite(np.atleast_2d(arr)))[0][0])
            raise ClipFormatError(f"{where}: '{key}' has NaN or infinite values (first at frame/row {t_bad})")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ClipFormatError(f"{where}: frame rate must be > 0, found {fps}")
    return SmplParams(model, g, betas, poses, transl, fps)


def body_model_root(body_model_dir: str | os.PathLike[str] | None, where: str) -> Path:
    """The body-model directory: the argument, else ``$WBR_BODY_MODELS``.

    Raises:
        BodyModelError: neither is set, or the directory does not exist.
    """
    chosen = body_model_dir if body_model_dir is not None else os.environ.get(BODY_MODEL_ENV)
    if not chosen:
        raise BodyModelError(
            f"{where}: SMPL-family parameters need a body model: give --body-model DIR or set "
            f"{BODY_MODEL_ENV}=DIR, with DIR/smplh/SMPLH_MALE.npz, DIR/smplx/SMPLX_NEUTRAL.npz, "
            "DIR/smpl/SMPL_NEUTRAL.npz ... (licensed: download them from smpl-x.is.tue.mpg.de / "
            "mano.is.tue.mpg.de; wbr never ships them)"
        )
    root = Path(chosen).expanduser()
    if not root.is_dir():
        raise BodyModelError(f"{where}: body-model directory {root} does not exist")
    return root


def body_model_candidates(root: Path, model_type: str, gender: str) -> list[Path]:
    """Where a model is looked for, in order (npz first, then pkl, smplx's layout then AMASS's)."""
    stem = f"{model_type.upper()}_{gender.upper()}"
    out: list[Path] = []
    for ext in ("npz", "pkl"):
        out += [root / model_type / f"{stem}.{ext}", root / f"{stem}.{ext}", root / model_type / gender / f"model.{ext}"]
    return out


def find_body_model(body_model_dir: str | os.PathLike[str] | None, model_type: str, gender: str, where: str) -> Path:
    """The body-model file for ``model_type`` and ``gender``.

    Raises:
        BodyModelError: no candidate file exists; the message lists the paths looked for.
    """
    root = body_model_root(body_model_dir, where)
    candidates = body_model_candidates(root, model_type, gender)
    for c in candidates:
        if c.is_file():
            return c
    shown = ", ".join(str(c) for c in candidates if c.suffix == ".npz")
    raise BodyModelError(
        f"{where}: needs the {model_type.upper()} {gender} body model: put it at one of {shown} "
        f"(directory from --body-model or {BODY_MODEL_ENV}); --gender picks another gender"
    )


def load_body_model(path: Path, where: str) -> dict[str, NDArray[np.float64]]:
    """The arrays of a body-model file that the joint computation reads (:data:`MODEL_KEYS`).

    Raises:
        BodyModelError: unreadable file, a pickled object inside an npz, a refused pickle, a key missing.
    """
    label = f"{where}: body model {path}"
    data: dict[str, Any] = {}
    if path.suffix == ".pkl":
        try:
            raw = load_data_pickle(path, allow_sparse=True, where=str(path), error=BodyModelError)
        except UnsafePickleError as exc:
            raise BodyModelError(
                f"{exc}. A .pkl body model may hold only numpy / scipy arrays (the chumpy-era releases "
                "do not): use the .npz release of the model (SMPL-X, SMPL+H) or SMPL v1.1.0, or convert "
                "it with the smplx repository's tools/clean_ch.py and save the arrays as .npz in its place"
            ) from exc
        if not isinstance(raw, dict):
            raise BodyModelError(f"{label}: expected a dict of arrays, found {type(raw).__name__}")
        data = raw
    else:
        try:
            with np.load(path, allow_pickle=False) as d:
                for key in MODEL_KEYS:
                    if key in d.files:
                        data[key] = d[key]
        except ValueError as exc:
            raise BodyModelError(
                f"{label}: holds pickled objects, which wbr does not load ({exc}); re-save it with "
                "numpy arrays only"
            ) from exc
        except (OSError, zipfile.BadZipFile, EOFError) as exc:
            raise BodyModelError(f"{label}: not a readable npz ({exc})") from exc
    missing = [k for k in MODEL_KEYS if k not in data]
    if missing:
        raise BodyModelError(f"{label}: missing key(s) {missing}; a SMPL-family model file has {list(MODEL_KEYS)}")
    out: dict[str, NDArray[np.float64]] = {}
    for key in MODEL_KEYS:
        value = data[key]
        if hasattr(value, "toarray"):  # scipy sparse J_regressor of the .pkl releases
            value = value.toarray()
        out[key] = np.asarray(value, dtype=np.float64)
    return out


def smpl_joint_positions(
    params: SmplParams, model: dict[str, NDArray[np.float64]], where: str
) -> NDArray[np.float64]:
    """(T, 22, 3) body-joint positions (file axes, metres) of the parameters on the model.

    Raises:
        BodyModelError: the model's joint count or vertex count does not fit.
    """
    try:
        import torch
        from smplx.lbs import batch_rigid_transform, batch_rodrigues, blend_shapes, vertices2joints
    except ImportError as exc:
        raise BodyModelError(
            f"{where}: reading SMPL-family parameters needs the smplx package ({exc}): pip install 'wbr[smpl]'"
        ) from exc

    n_joints = MODEL_JOINTS[params.model_type]
    v_template, shapedirs = model["v_template"], model["shapedirs"]
    regressor, kintree = model["J_regressor"], model["kintree_table"]
    n_verts = v_template.shape[0]
    if v_template.shape != (n_verts, 3) or shapedirs.ndim != 3 or shapedirs.shape[:2] != (n_verts, 3):
        raise BodyModelError(
            f"{where}: body model v_template {v_template.shape} / shapedirs {shapedirs.shape} are not (V, 3) / (V, 3, B)"
        )
    if regressor.shape != (n_joints, n_verts) or kintree.shape[-1] != n_joints:
        raise BodyModelError(
            f"{where}: the {params.model_type.upper()} parameters need a model with {n_joints} joints; the "
            f"body model's J_regressor is {regressor.shape}, kintree_table {kintree.shape}"
        )
    n_betas = min(params.betas.size, shapedirs.shape[2], SHAPE_SPACE[params.model_type])
    if np.any(params.betas[n_betas:] != 0):
        log.warning("%s: the body model has %d shape coefficients; betas beyond them are ignored", where, n_betas)
    parents = kintree[0].astype(np.int64)
    parents[0] = -1
    dtype = torch.float64
    betas = torch.as_tensor(params.betas[None, :n_betas], dtype=dtype)
    v_shaped = torch.as_tensor(v_template, dtype=dtype)[None] + (
        blend_shapes(betas, torch.as_tensor(shapedirs[:, :, :n_betas], dtype=dtype)) if n_betas else 0.0
    )
    rest = vertices2joints(torch.as_tensor(regressor, dtype=dtype), v_shaped)  # (1, J, 3)
    parents_t = torch.as_tensor(parents, dtype=torch.long)
    out = np.empty((params.poses.shape[0], BODY_JOINTS, 3))
    with torch.no_grad():
        for start in range(0, params.poses.shape[0], CHUNK):
            pose = torch.as_tensor(params.poses[start : start + CHUNK], dtype=dtype)
            b = pose.shape[0]
            rots = batch_rodrigues(pose.reshape(-1, 3)).reshape(b, n_joints, 3, 3)
            posed, _ = batch_rigid_transform(rots, rest.expand(b, -1, -1), parents_t, dtype=dtype)
            out[start : start + b] = posed[:, :BODY_JOINTS].numpy()
    return out + params.transl[:, None, :]


def read_smpl_clip(
    path: str | os.PathLike[str],
    *,
    body_model_dir: str | os.PathLike[str] | None = None,
    gender: str | None = None,
    up: str | None = None,
    fps: float | None = None,
) -> HumanClip:
    """A clip of the 22 SMPL body joints (metres, z up, names of :data:`SMPL24_JOINTS`).

    Args:
        path: AMASS / SMPL parameter npz.
        body_model_dir: the body-model directory (else ``$WBR_BODY_MODELS``).
        gender: override the file's gender.
        up: the file's axis convention (:data:`UP_AXES`; AMASS and default: "z").
        fps: frame-rate override (required when the file has none).

    Raises:
        ClipFormatError / BodyModelError: see :func:`read_smpl_params`, :func:`find_body_model`,
            :func:`load_body_model`.
    """
    where = str(path)
    params = read_smpl_params(path, gender=gender)
    rate = fps if fps is not None else params.fps
    if rate is None:
        raise ClipFormatError(f"{where}: no frame rate in the file (mocap_framerate / fps): give --fps")
    axes = up or "z"
    if axes not in AXIS_ROTATIONS:
        raise ClipFormatError(f"{where}: unknown axis convention '{axes}'; expected one of {list(UP_AXES)}")
    model_path = find_body_model(body_model_dir, params.model_type, params.gender, where)
    model = load_body_model(model_path, where)
    joints = smpl_joint_positions(params, model, where)
    joints = np.einsum("ij,tkj->tki", AXIS_ROTATIONS[axes], joints)
    log.info("%s: %s %s body model %s, %d betas", where, params.model_type, params.gender, model_path, params.betas.size)
    return HumanClip(
        positions=joints,
        joint_names=SMPL24_JOINTS[:BODY_JOINTS],
        parents=np.asarray(SMPL24_PARENTS[:BODY_JOINTS], dtype=np.int64),
        fps=float(rate),
        skeleton="smpl",
        source=f"{Path(where).name} ({params.model_type.upper()} parameters, {params.gender} model)",
    )
