"""Inputs: AMASS/SMPL parameters through a (synthetic) body model, keypoint layouts, absurd values.

Body models are licensed and never shipped: :func:`write_body_model` builds a tiny model in the
SMPL-family npz layout (v_template, shapedirs, posedirs, J_regressor, weights, kintree_table, f,
plus the hand/landmark keys SMPL-H/SMPL-X files carry), with one vertex per joint so the joint
regressor reads the joints off the template, and the real loading and kinematics code runs on it.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.errors import ClipFormatError, UnknownJointError
from wbr.io.keypoints import AXIS_ROTATIONS, COCO17_JOINTS, H36M17_JOINTS, SMPL24_JOINTS, SMPL24_PARENTS
from wbr.io.load import InputOptions, import_clip, load_clip
from wbr.io.smpl import BODY_MODEL_ENV, MODEL_JOINTS, BodyModelError
from wbr.skeleton import CANONICAL_JOINTS, JOINT_INDEX

try:
    import smplx  # noqa: F401

    HAVE_SMPLX = True
except ImportError:  # the optional extra "smpl" (in the "test" extra) is not installed
    HAVE_SMPLX = False
needs_smplx = pytest.mark.skipif(not HAVE_SMPLX, reason="smplx not installed (pip install 'wbr[smpl]')")

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "examples" / "clips" / "walk.npz"

#: Rest pose of the 22 SMPL body joints in SMPL's model frame (y up, facing +z, left = +x), metres.
REST_BODY = {
    "pelvis": (0.0, 0.95, 0.0), "left_hip": (0.09, 0.87, 0.0), "right_hip": (-0.09, 0.87, 0.0),
    "spine1": (0.0, 1.05, 0.0), "left_knee": (0.1, 0.5, 0.01), "right_knee": (-0.1, 0.5, 0.01),
    "spine2": (0.0, 1.18, 0.0), "left_ankle": (0.1, 0.09, -0.03), "right_ankle": (-0.1, 0.09, -0.03),
    "spine3": (0.0, 1.25, 0.0), "left_foot": (0.11, 0.03, 0.1), "right_foot": (-0.11, 0.03, 0.1),
    "neck": (0.0, 1.45, 0.0), "left_collar": (0.08, 1.38, 0.0), "right_collar": (-0.08, 1.38, 0.0),
    "head": (0.0, 1.6, 0.02), "left_shoulder": (0.18, 1.4, 0.0), "right_shoulder": (-0.18, 1.4, 0.0),
    "left_elbow": (0.45, 1.4, 0.0), "right_elbow": (-0.45, 1.4, 0.0), "left_wrist": (0.7, 1.4, 0.0),
    "right_wrist": (-0.7, 1.4, 0.0),
}  # fmt: skip
N_BETAS = 16
#: Beta 0 lengthens both shins: it moves the ankles and feet this far down per unit (metres).
BETA0_SHIN_M = 0.05


def model_parents(model_type: str) -> list[int]:
    """SMPL-family kinematic tree: the 22 body joints, then hands / face as the real models order them."""
    body = list(SMPL24_PARENTS[:22])
    if model_type == "smpl":
        return body + [20, 21]
    fingers: list[int] = []
    for wrist in (20, 21):
        for _ in range(5):
            base = 22 + len(fingers) + (3 if model_type == "smplx" else 0)
            fingers += [wrist, base, base + 1]
    if model_type == "smplh":
        return body + fingers
    return body + [15, 15, 15] + fingers


def rest_joints(model_type: str) -> np.ndarray:
    parents = model_parents(model_type)
    rest = np.array([REST_BODY[n] for n in SMPL24_JOINTS[:22]] + [(0.0, 0.0, 0.0)] * (len(parents) - 22))
    for j in range(22, len(parents)):
        rest[j] = rest[parents[j]] + np.array([0.03 * np.sign(rest[parents[j]][0] or 1.0), -0.01, 0.0])
    return rest


def write_body_model(path: Path, model_type: str) -> Path:
    """A tiny SMPL-family body model npz (one vertex per joint, plus 4 spare vertices)."""
    j = MODEL_JOINTS[model_type]
    rest = rest_joints(model_type)
    v = np.concatenate([rest, np.zeros((4, 3))])
    n_verts = len(v)
    shapedirs = np.zeros((n_verts, 3, N_BETAS if model_type != "smplx" else 20))
    for name in ("left_ankle", "right_ankle", "left_foot", "right_foot"):
        shapedirs[SMPL24_JOINTS.index(name), 1, 0] = -BETA0_SHIN_M
    regressor = np.zeros((j, n_verts))
    regressor[np.arange(j), np.arange(j)] = 1.0
    parents = np.array(model_parents(model_type), dtype=np.int64)
    parents[0] = 4294967295  # as the real files store the root's parent (uint32 -1)
    arrays = {
        "v_template": v,
        "shapedirs": shapedirs,
        "posedirs": np.zeros((n_verts, 3, 9 * (j - 1))),
        "J_regressor": regressor,
        "weights": np.eye(n_verts, j),
        "kintree_table": np.stack([parents, np.arange(j)]),
        "f": np.array([[0, 1, 2]], dtype=np.int64),
    }
    if model_type in ("smplh", "smplx"):
        for side in "lr":
            arrays[f"hands_components{side}"] = np.eye(45)
            arrays[f"hands_mean{side}"] = np.zeros(45)
    if model_type == "smplx":
        arrays["lmk_faces_idx"] = np.zeros(1, dtype=np.int64)
        arrays["lmk_bary_coords"] = np.full((1, 3), 1.0 / 3.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


def _rx(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def amass_file(path: Path, model_type: str, frames: int = 12, betas: np.ndarray | None = None,
               knee: float = 0.0) -> Path:
    """An AMASS-layout parameter file: root turned y up -> z up (as AMASS stores it), walking +x."""
    j = MODEL_JOINTS[model_type]
    poses = np.zeros((frames, 3 * j))
    poses[:, 0] = np.pi / 2  # root orientation: +90 deg about x, SMPL's y up -> z up
    poses[:, 3 * SMPL24_JOINTS.index("left_knee")] = knee
    trans = np.zeros((frames, 3))
    trans[:, 0] = np.linspace(0.0, 0.5, frames)
    keys = {"poses": poses, "trans": trans, "betas": np.zeros(N_BETAS) if betas is None else betas,
            "gender": np.array("male")}
    if model_type == "smplx":
        keys["mocap_frame_rate"] = np.array(60.0)
        keys["surface_model_type"] = np.array("smplx")
    else:
        keys["mocap_framerate"] = np.array(60.0)
    np.savez(path, **keys)  # type: ignore[arg-type]
    return path


@pytest.fixture()
def models(tmp_path: Path) -> Path:
    """A body-model directory in smplx's layout with male SMPL, SMPL-H and SMPL-X models."""
    root = tmp_path / "body_models"
    for kind in ("smpl", "smplh", "smplx"):
        write_body_model(root / kind / f"{kind.upper()}_MALE.npz", kind)
    return root


def expected_world(model_type: str, betas0: float = 0.0, knee: float = 0.0) -> np.ndarray:
    """(22, 3) joints of frame 0 computed by hand: shape, one knee rotation, root y up -> z up."""
    rest = rest_joints(model_type)[:22].copy()
    for name in ("left_ankle", "right_ankle", "left_foot", "right_foot"):
        rest[SMPL24_JOINTS.index(name), 1] -= BETA0_SHIN_M * betas0
    k = SMPL24_JOINTS.index("left_knee")
    for name in ("left_ankle", "left_foot"):
        i = SMPL24_JOINTS.index(name)
        rest[i] = rest[k] + _rx(knee) @ (rest[i] - rest[k])
    root = rest[0]
    return (rest - root) @ _rx(np.pi / 2).T + root


@needs_smplx
@pytest.mark.parametrize("model_type", ["smpl", "smplh", "smplx"])
def test_amass_joints_come_from_the_body_model_with_shape_and_pose(
    tmp_path: Path, models: Path, model_type: str
) -> None:
    from wbr.io.smpl import read_smpl_clip

    betas = np.zeros(N_BETAS)
    betas[0] = 2.0
    src = amass_file(tmp_path / f"{model_type}.npz", model_type, betas=betas, knee=0.6)
    raw = read_smpl_clip(src, body_model_dir=models)
    assert raw.positions.shape == (12, 22, 3) and raw.fps == 60.0
    assert raw.joint_names == SMPL24_JOINTS[:22]
    np.testing.assert_allclose(raw.positions[0], expected_world(model_type, 2.0, 0.6), atol=1e-6)
    # The translation is applied per frame.
    np.testing.assert_allclose(raw.positions[-1] - raw.positions[0], np.tile([0.5, 0.0, 0.0], (22, 1)), atol=1e-9)
    # Through the importer: canonical, z up, feet on the ground, head on top.
    clip = load_clip(src, inputs=InputOptions(body_model=str(models)))
    assert clip.joint_names == CANONICAL_JOINTS
    p = clip.positions
    assert p[:, JOINT_INDEX["head"], 2].min() > 1.0
    assert abs(p[:, [JOINT_INDEX["left_toe"], JOINT_INDEX["right_toe"]], 2].min() - 0.02) < 0.05
    # The shape coefficient lengthened the right shin by 2 x 5 cm (the left knee is bent).
    shin = np.linalg.norm(p[0, JOINT_INDEX["right_ankle"]] - p[0, JOINT_INDEX["right_knee"]])
    knee, ankle = np.array(REST_BODY["right_knee"]), np.array(REST_BODY["right_ankle"])
    assert shin == pytest.approx(np.hypot(knee[1] - ankle[1] + 2 * BETA0_SHIN_M, knee[2] - ankle[2]), abs=1e-6)  # smplx adds 1e-8 to rotation vectors
    # Left stays left: facing -y after the root rotation, the left hip is at +x.
    assert p[0, JOINT_INDEX["left_hip"], 0] > p[0, JOINT_INDEX["right_hip"], 0]


@needs_smplx
def test_smplx_fit_files_and_amass_stage_ii_keys(tmp_path: Path, models: Path) -> None:
    """A smplx-style fit (global_orient, body_pose (T, 63), transl, betas (1, B), fps) gives the
    same joints as the AMASS file of the same motion; AMASS's extra keys are not read."""
    from wbr.io.smpl import read_smpl_clip

    betas = np.zeros(N_BETAS)
    betas[0] = 1.0
    amass = amass_file(tmp_path / "a.npz", "smplx", betas=betas, knee=0.4)
    d = dict(np.load(amass))
    np.savez(tmp_path / "fit.npz", global_orient=d["poses"][:, None, :3], body_pose=d["poses"][:, 3:66],
             transl=d["trans"], betas=betas[None], fps=60.0, model_type="smplx", gender="male")
    ref = read_smpl_clip(amass, body_model_dir=models)
    fit = read_smpl_clip(tmp_path / "fit.npz", body_model_dir=models)
    np.testing.assert_allclose(fit.positions, ref.positions, atol=1e-12)
    # An object array among the keys wbr does not read (AMASS stage-ii marker metadata) is harmless.
    np.savez(tmp_path / "b.npz", **d, markers_latent_vids=np.array([{"a": 1}], dtype=object))
    np.testing.assert_allclose(read_smpl_clip(tmp_path / "b.npz", body_model_dir=models).positions, ref.positions)


@needs_smplx
def test_body_model_from_env_and_clear_errors_when_missing(
    tmp_path: Path, models: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = amass_file(tmp_path / "a.npz", "smplh")
    monkeypatch.delenv(BODY_MODEL_ENV, raising=False)
    with pytest.raises(BodyModelError, match=rf"a\.npz: .*--body-model DIR or set {BODY_MODEL_ENV}"):
        load_clip(src)
    monkeypatch.setenv(BODY_MODEL_ENV, str(models))
    assert load_clip(src).num_frames == 12
    with pytest.raises(BodyModelError, match=r"SMPLH female body model: put it at one of .*SMPLH_FEMALE\.npz"):
        load_clip(src, inputs=InputOptions(gender="female"))


@needs_smplx
def test_amass_layout_of_the_model_directory_is_found(tmp_path: Path) -> None:
    root = tmp_path / "amass_models"
    write_body_model(root / "smplh" / "male" / "model.npz", "smplh")
    src = amass_file(tmp_path / "a.npz", "smplh")
    assert load_clip(src, inputs=InputOptions(body_model=str(root))).num_frames == 12


@needs_smplx
def test_pickled_body_models_never_run_code(tmp_path: Path) -> None:
    """A chumpy-era .pkl (any class) is refused with advice; a plain-array .pkl (SMPL v1.1.0) loads."""
    import scipy.sparse

    src = amass_file(tmp_path / "a.npz", "smpl")
    root = tmp_path / "pkl_models"
    npz = write_body_model(tmp_path / "m.npz", "smpl")
    arrays = dict(np.load(npz))
    arrays["J_regressor"] = scipy.sparse.csc_matrix(arrays["J_regressor"])
    (root / "smpl").mkdir(parents=True)
    with open(root / "smpl" / "SMPL_MALE.pkl", "wb") as fh:
        pickle.dump(arrays, fh, protocol=2)
    assert load_clip(src, inputs=InputOptions(body_model=str(root))).num_frames == 12

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self) -> tuple:
            return (open, (str(marker), "w"))

    with open(root / "smpl" / "SMPL_MALE.pkl", "wb") as fh:
        pickle.dump({**arrays, "v_template": Payload()}, fh)
    with pytest.raises(BodyModelError, match=r"refused to load.*(io|builtins)\.open.*use the \.npz release"):
        load_clip(src, inputs=InputOptions(body_model=str(root)))
    assert not marker.exists()
    # An npz body model with a pickled object array is refused too (wbr never sets allow_pickle).
    obj = tmp_path / "obj_models"
    (obj / "smpl").mkdir(parents=True)
    np.savez(obj / "smpl" / "SMPL_MALE.npz", **{**arrays, "J_regressor": np.array([Payload()], dtype=object)})
    with pytest.raises(BodyModelError, match="holds pickled objects"):
        load_clip(src, inputs=InputOptions(body_model=str(obj)))
    assert not marker.exists()


@needs_smplx
def test_wrong_model_for_the_parameters_is_named(tmp_path: Path) -> None:
    root = tmp_path / "m"
    write_body_model(root / "smplh" / "SMPLH_MALE.npz", "smpl")  # 24 joints where 52 are needed
    src = amass_file(tmp_path / "a.npz", "smplh")
    with pytest.raises(BodyModelError, match=r"need a model with 52 joints; the body model's J_regressor is \(24, 28\)"):
        load_clip(src, inputs=InputOptions(body_model=str(root)))


def test_importing_a_clip_never_loads_torch() -> None:
    """``import wbr`` and reading BVH/npz/keypoint clips and trajectories keep torch and smplx unloaded."""
    code = (
        "import sys, wbr, wbr.io.load, wbr.io.foreign, wbr.io.writers, wbr.cli\n"
        f"wbr.io.load.load_clip({str(WALK)!r})\n"
        "bad = [m for m in ('torch', 'smplx') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


# --- keypoint layouts -------------------------------------------------------------------------


def _walk() -> np.ndarray:
    return np.asarray(np.load(WALK)["positions"], dtype=np.float64)


def _c(p: np.ndarray, name: str) -> np.ndarray:
    return p[:, JOINT_INDEX[name]]


def coco_from(p: np.ndarray) -> np.ndarray:
    """COCO-17 keypoints (z up) made from canonical positions: face points around the head."""
    across = _c(p, "left_hip") - _c(p, "right_hip")
    left = across / np.linalg.norm(across, axis=1, keepdims=True)
    fwd = np.cross(left, [0.0, 0.0, 1.0])
    head = _c(p, "head")
    face = {
        "nose": head + 0.1 * fwd, "left_eye": head + 0.08 * fwd + 0.03 * left,
        "right_eye": head + 0.08 * fwd - 0.03 * left, "left_ear": head + 0.07 * left,
        "right_ear": head - 0.07 * left,
    }  # fmt: skip
    return np.stack([face[n] if n in face else _c(p, n) for n in COCO17_JOINTS], axis=1)


def h36m_from(p: np.ndarray) -> np.ndarray:
    names = {"hip": "pelvis", "spine": "spine", "thorax": "neck"}
    up = np.array([0.0, 0.0, 1.0])
    extra = {"nose": _c(p, "head") - 0.05 * up, "head_top": _c(p, "head") + 0.05 * up}
    return np.stack([extra[n] if n in extra else _c(p, names.get(n, n)) for n in H36M17_JOINTS], axis=1)


def to_camera(p: np.ndarray) -> np.ndarray:
    """z-up world -> camera axes (x right, y down, z forward), the inverse of the y-down rule."""
    return p @ AXIS_ROTATIONS["y-down"]


def test_smpl24_keypoints_are_the_smpl_preset(tmp_path: Path) -> None:
    p = _walk()
    smpl = {
        "pelvis": "pelvis", "left_hip": "left_hip", "right_hip": "right_hip", "left_knee": "left_knee",
        "right_knee": "right_knee", "left_ankle": "left_ankle", "right_ankle": "right_ankle",
        "spine3": "spine", "left_foot": "left_toe", "right_foot": "right_toe", "neck": "neck",
        "head": "head", "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder",
        "left_elbow": "left_elbow", "right_elbow": "right_elbow", "left_wrist": "left_wrist",
        "right_wrist": "right_wrist", "spine1": "pelvis", "spine2": "spine", "left_collar": "neck",
        "right_collar": "neck", "left_hand": "left_wrist", "right_hand": "right_wrist",
    }  # fmt: skip
    kp = np.stack([_c(p, smpl[n]) for n in SMPL24_JOINTS], axis=1)
    np.savez(tmp_path / "smpl24.npz", keypoints=kp, fps=30.0)
    report = import_clip(tmp_path / "smpl24.npz")
    assert report.preset == "smpl24"
    np.testing.assert_allclose(report.clip.positions, p, atol=1e-9)
    # The 22 body joints (HumanML3D's new_joints: y up) as a bare array.
    np.save(tmp_path / "smpl22.npy", kp[:, :22] @ AXIS_ROTATIONS["y"])
    report = import_clip(tmp_path / "smpl22.npy", fps=30.0)
    assert report.preset == "smpl22"
    np.testing.assert_allclose(report.clip.positions, p, atol=1e-9)


@pytest.mark.parametrize("layout", ["coco17", "h36m17"])
def test_pose_estimator_layouts_synthesise_the_missing_joints(tmp_path: Path, layout: str) -> None:
    p = _walk()
    kp = coco_from(p) if layout == "coco17" else h36m_from(p)
    np.savez(tmp_path / "k.npz", keypoints=to_camera(kp), fps=30.0, layout=layout)
    clip = import_clip(tmp_path / "k.npz").clip
    q = clip.positions
    dz = q[0, JOINT_INDEX["left_knee"], 2] - p[0, JOINT_INDEX["left_knee"], 2]  # grounding may differ
    shift = np.array([0.0, 0.0, dz])
    for name in ("left_hip", "right_knee", "left_ankle", "right_shoulder", "left_elbow", "right_wrist"):
        np.testing.assert_allclose(_c(q, name), _c(p, name) + shift, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(_c(q, "pelvis"), 0.5 * (_c(q, "left_hip") + _c(q, "right_hip"))
                               if layout == "coco17" else _c(p, "pelvis") + shift, atol=1e-9)
    np.testing.assert_allclose(_c(q, "head"), _c(p, "head") + shift, atol=1e-9)
    neck = _c(q, "neck")
    np.testing.assert_allclose(_c(q, "spine"), _c(q, "pelvis") + 2.0 / 3.0 * (neck - _c(q, "pelvis")), atol=1e-9)
    # Toes: ahead of the ankle where the hips face, 0.3 shin lengths, 0.1 shin lengths lower.
    fwd = np.cross(_c(q, "left_hip") - _c(q, "right_hip"), [0.0, 0.0, 1.0])
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    for side in ("left", "right"):
        toe = _c(q, f"{side}_toe") - _c(q, f"{side}_ankle")
        shin = np.linalg.norm(_c(q, f"{side}_knee") - _c(q, f"{side}_ankle"), axis=1)
        np.testing.assert_allclose(np.sum(toe * fwd, axis=1), 0.3 * shin, atol=1e-9)
        np.testing.assert_allclose(toe[:, 2], -0.1 * shin, atol=1e-9)


def test_seventeen_keypoints_need_a_layout_name(tmp_path: Path) -> None:
    np.savez(tmp_path / "k.npz", keypoints=to_camera(coco_from(_walk())), fps=30.0)
    with pytest.raises(UnknownJointError, match=r"17 keypoints per frame fit several layouts.*coco17.*h36m17"):
        load_clip(tmp_path / "k.npz")
    assert load_clip(tmp_path / "k.npz", skeleton="coco17").num_frames == 123
    np.save(tmp_path / "k.npy", to_camera(coco_from(_walk())))
    with pytest.raises(ClipFormatError, match="give --fps"):
        load_clip(tmp_path / "k.npy", skeleton="coco")
    assert load_clip(tmp_path / "k.npy", skeleton="coco", fps=30.0).fps == 30.0


def test_low_confidence_keypoints_are_filled_over_time(tmp_path: Path) -> None:
    p = _walk()
    kp = to_camera(coco_from(p))
    conf = np.ones(kp.shape[:2])
    knee = COCO17_JOINTS.index("left_knee")
    conf[10:21, knee] = 0.05
    lost = kp.copy()
    lost[10:21, knee] = np.nan  # what an estimator writes for a lost joint
    np.savez(tmp_path / "k.npz", keypoints=np.concatenate([lost, conf[..., None]], axis=2), fps=30.0,
             layout="coco17")
    q = load_clip(tmp_path / "k.npz").positions
    assert np.isfinite(q).all()
    before, after = q[9, JOINT_INDEX["left_knee"]], q[21, JOINT_INDEX["left_knee"]]
    for t in range(10, 21):
        np.testing.assert_allclose(q[t, JOINT_INDEX["left_knee"]], before + (t - 9) / 12 * (after - before), atol=1e-9)
    # A separate confidence key works the same; a needed joint never confident is named.
    conf[:, COCO17_JOINTS.index("right_ear")] = 0.0
    np.savez(tmp_path / "c.npz", keypoints=lost, confidence=conf, fps=30.0, layout="coco17")
    with pytest.raises(ClipFormatError, match=r"c\.npz: joint 'right_ear' has confidence below 0\.3 on every frame"):
        load_clip(tmp_path / "c.npz")
    # Unused joints (COCO's eyes) may be lost entirely.
    conf[:, COCO17_JOINTS.index("right_ear")] = 1.0
    conf[:, COCO17_JOINTS.index("left_eye")] = 0.0
    np.savez(tmp_path / "e.npz", keypoints=lost, confidence=conf, fps=30.0, layout="coco17")
    assert np.isfinite(load_clip(tmp_path / "e.npz").positions).all()


def test_axis_conventions(tmp_path: Path) -> None:
    """The same motion stored z up, y up and camera y down imports to the same canonical clip."""
    p = _walk()
    kp = coco_from(p)
    clips = []
    for up in ("z", "y", "y-down"):
        np.savez(tmp_path / f"{up}.npz", keypoints=kp @ AXIS_ROTATIONS[up], fps=30.0, layout="coco17")
        clips.append(load_clip(tmp_path / f"{up}.npz", inputs=InputOptions(up=up)).positions)
    np.testing.assert_allclose(clips[1], clips[0], atol=1e-9)
    np.testing.assert_allclose(clips[2], clips[0], atol=1e-9)


# --- absurd values ----------------------------------------------------------------------------


def _canonical_npz(path: Path, positions: np.ndarray) -> Path:
    d = np.load(WALK)
    np.savez(path, positions=positions, joint_names=d["joint_names"], parents=d["parents"], fps=d["fps"])
    return path


@pytest.mark.parametrize(
    ("value", "frame", "joint", "message"),
    [
        (np.inf, 5, "left_knee", r"frame 5, joint 'left_knee' is \[inf, .*not finite"),
        (1e308, 7, "right_wrist", r"frame 7.*right_wrist"),
        (1000.0, 9, "head", r"frame 9, joint 'head' is at .* m, .* m from the origin"),
    ],
)
def test_absurd_values_name_file_frame_and_joint(
    tmp_path: Path, value: float, frame: int, joint: str, message: str
) -> None:
    p = _walk()
    p[frame, JOINT_INDEX[joint], 0] = value
    src = _canonical_npz(tmp_path / "bad.npz", p)
    with pytest.raises(ClipFormatError, match=r"bad\.npz: .*(" + message + ")"):
        load_clip(src)


def test_a_ten_metre_bone_is_named(tmp_path: Path) -> None:
    p = _walk()
    p[40, JOINT_INDEX["left_wrist"], 2] += 10.0
    with pytest.raises(ClipFormatError, match=r"frame 40: the bone 'left_elbow' -> 'left_wrist' is (9\.[89]|10\.\d)\d* m long"):
        load_clip(_canonical_npz(tmp_path / "bad.npz", p))
    kp = to_camera(coco_from(_walk()))
    kp[3, COCO17_JOINTS.index("left_ankle")] = np.nan
    np.savez(tmp_path / "k.npz", keypoints=kp, fps=30.0, layout="coco17")
    with pytest.raises(ClipFormatError, match=r"k\.npz: keypoints at frame 3, joint 'left_ankle'.*not finite"):
        load_clip(tmp_path / "k.npz")
    # Keypoints in millimetres read as metres: a bone a thousand times too long, the unit named.
    np.savez(tmp_path / "mm.npz", keypoints=to_camera(coco_from(_walk())) * 1000.0, fps=30.0, layout="coco17")
    with pytest.raises(ClipFormatError, match=r"mm\.npz: .*(from the origin|long).*--units"):
        load_clip(tmp_path / "mm.npz")
    assert load_clip(tmp_path / "mm.npz", units="mm").num_frames == 123


def test_amass_with_non_finite_parameters_is_named(tmp_path: Path, models: Path) -> None:
    src = amass_file(tmp_path / "a.npz", "smplh")
    d = dict(np.load(src))
    d["trans"][4, 1] = np.nan
    np.savez(src, **d)
    with pytest.raises(ClipFormatError, match=r"a\.npz: 'trans' has NaN or infinite values \(first at frame/row 4\)"):
        load_clip(src, inputs=InputOptions(body_model=str(models)))


def test_bvh_with_overflowing_values_is_a_clear_error(tmp_path: Path) -> None:
    text = (ROOT / "tests" / "data" / "stick_mb_cm.bvh").read_text()
    head, motion = text.split("MOTION", 1)
    lines = motion.strip().splitlines()
    values = lines[3].split()
    values[0] = "1e308"
    lines[3] = " ".join(values)
    bad = tmp_path / "bad.bvh"
    bad.write_text(head + "MOTION\n" + "\n".join(lines) + "\n")
    with pytest.raises(ClipFormatError, match=r"bad\.bvh: joint positions at frame 1, joint .pelvis. is (at|\[)"):
        load_clip(bad)


@needs_smplx
def test_cli_exit_codes_for_inputs(tmp_path: Path, models: Path) -> None:
    runner = CliRunner()
    p = _walk()
    p[5, JOINT_INDEX["left_knee"], 1] = np.inf
    bad = _canonical_npz(tmp_path / "bad.npz", p)
    res = runner.invoke(cli, ["import", str(bad), "-o", str(tmp_path / "out.npz")])
    assert res.exit_code == 2 and "bad.npz" in res.output and "frame 5" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "out.npz").exists()
    src = amass_file(tmp_path / "a.npz", "smplx")
    res = runner.invoke(cli, ["import", str(src), "-o", str(tmp_path / "a_clip.npz"), "--body-model", str(models)])
    assert res.exit_code == 0, res.output
    assert "preset smpl" in res.output and load_clip(tmp_path / "a_clip.npz").num_frames == 12
    res = runner.invoke(cli, ["import", str(src), "-o", str(tmp_path / "b.npz"), "--body-model", str(tmp_path / "none")])
    assert res.exit_code == 2 and "does not exist" in res.output
