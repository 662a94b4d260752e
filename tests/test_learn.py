"""Tests of the learned prior: graph convolutions, decoder geometry, training, checkpoints, prior."""

from __future__ import annotations

import dataclasses
import fractions
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from wbr.errors import CheckpointError
from wbr.learn import losses
from wbr.learn.checkpoint import WEIGHTS_FILE, load_model, save_model
from wbr.learn.config import AugmentConfig, LearnConfig
from wbr.learn.dataset import sample_bodies
from wbr.learn.evaluate import protocol_table
from wbr.learn.features import (
    body_scale_m,
    features_from_positions,
    heading_yaw,
    pose_from_directions,
    world_from_features,
)
from wbr.learn.graph import DirectedGraphConv, EdgeNodeGraphConv
from wbr.learn.model import bone_vectors, create_model
from wbr.learn.train import TrainingData, make_optimizers, train, train_step
from wbr.priors.registry import get_prior
from wbr.skeleton import BONES, CANONICAL_JOINTS, CANONICAL_PARENTS

TINY = LearnConfig(channels=(4, 6, 8), window=16, batch_size=4, steps=6, checkpoint_every=3, log_every=1)


def synthetic_motion(t: int, seed: int, lengths: np.ndarray | None = None) -> np.ndarray:
    """A smooth canonical motion (T, 18, 3): a rest pose whose bones sway sinusoidally, walking forward."""
    rng = np.random.default_rng(seed)
    rest_dirs = np.zeros((17, 3))
    for k, (p, c) in enumerate(BONES):
        name = CANONICAL_JOINTS[c]
        side = 1.0 if name.startswith("left") else -1.0 if name.startswith("right") else 0.0
        if name.endswith("hip"):
            rest_dirs[k] = (0, side, -0.3)
        elif name.endswith("shoulder"):
            rest_dirs[k] = (0, side, 0.2)
        elif name.endswith("toe"):
            rest_dirs[k] = (1, 0, -0.2)
        elif name in ("spine", "neck", "head"):
            rest_dirs[k] = (0, 0, 1)
        else:
            rest_dirs[k] = (0, 0, -1)
    lengths = lengths if lengths is not None else np.array(
        [0.1, 0.42, 0.41, 0.12, 0.1, 0.42, 0.41, 0.12, 0.25, 0.2, 0.15, 0.18, 0.28, 0.25, 0.18, 0.28, 0.25]
    )
    ts = np.arange(t) / 30.0
    phase = rng.uniform(0, 2 * np.pi, size=(17, 3))
    dirs = rest_dirs[None] + 0.3 * np.sin(2 * np.pi * 1.2 * ts[:, None, None] + phase[None])
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    rel = pose_from_directions(dirs, lengths)
    root = np.stack([0.8 * ts + 0.1, 0.1 * np.sin(ts), 0.9 + 0.02 * np.sin(6 * ts)], axis=1)
    return rel + root[:, None, :]


def tiny_data(config: LearnConfig, seed: int = 0) -> TrainingData:
    """A small two-domain problem: human clips on varied bodies, a 'robot' with other proportions."""
    from wbr.learn.dataset import make_windows

    human = {f"h{i}": synthetic_motion(64, seed + i) for i in range(3)}
    robot_l = np.array([0.2, 0.35, 0.32, 0.13, 0.2, 0.35, 0.32, 0.13, 0.2, 0.2, 0.15, 0.3, 0.27, 0.26, 0.3, 0.27, 0.26])
    robot = {f"r{i}": synthetic_motion(64, 100 + i, robot_l) for i in range(2)}
    hw = make_windows([features_from_positions(p, 30.0) for p in human.values()], config.window, 8)
    rw = make_windows([features_from_positions(p, 30.0) for p in robot.values()], config.window, 8)
    return TrainingData(
        hw, rw, robot_l / body_scale_m(robot_l), robot_l, tuple(human), ("held",),
        {"held": synthetic_motion(64, 999)}, human, "synthetic", "synthetic",
    )


# ---------------------------------------------------------------- graph convolutions


def test_directed_graph_conv_matches_hand_computation_on_3_joint_chain() -> None:
    conv = DirectedGraphConv(1, 1, parents=(-1, 0, 1), activation="identity")
    with torch.no_grad():
        conv.w_self.weight.fill_(2.0)
        conv.w_self.bias.fill_(0.5)
        conv.w_child.weight.fill_(3.0)
        conv.w_parent.weight.fill_(5.0)
    x = torch.tensor([1.0, 10.0, 100.0]).reshape(1, 1, 3, 1)
    y = conv(x).reshape(3)
    # joint 0: 2*1 + 0.5 + 3*10 (child 1); joint 1: 2*10 + 0.5 + 3*100 + 5*1; joint 2: 2*100 + 0.5 + 5*10
    expected = torch.tensor([32.5, 325.5, 250.5])
    assert torch.allclose(y, expected)
    conv_sig = DirectedGraphConv(1, 1, parents=(-1, 0, 1), activation="sigmoid")
    conv_sig.load_state_dict(conv.state_dict())
    assert torch.allclose(conv_sig(x * 0.01).reshape(3), torch.sigmoid(conv(x * 0.01).reshape(3)))


def test_edge_node_graph_conv_matches_hand_computation_on_3_joint_chain() -> None:
    conv = EdgeNodeGraphConv(1, 1, 1, parents=(-1, 0, 1), activation="identity")
    with torch.no_grad():
        for lin, w in ((conv.w_edge, 1.0), (conv.w_minus, 2.0), (conv.w_plus, 3.0), (conv.w_self, 4.0),
                       (conv.w_child, 5.0), (conv.w_parent, 7.0)):
            lin.weight.fill_(w)
            if lin.bias is not None:
                lin.bias.zero_()
    x = torch.tensor([1.0, 2.0, 3.0]).reshape(1, 1, 3, 1)
    e = torch.tensor([0.5, 0.25]).reshape(1, 1, 2, 1)  # edges (0->1), (1->2)
    y = conv(x, e).reshape(3)
    e01 = 1 * 0.5 + 2 * 1 + 3 * 2  # 8.5
    e12 = 1 * 0.25 + 2 * 2 + 3 * 3  # 13.25
    expected = torch.tensor([4 * 1 + 5 * e01, 4 * 2 + 5 * e12 + 7 * e01, 4 * 3 + 7 * e12])
    assert torch.allclose(y, expected)


# ---------------------------------------------------------------- representation and decoder


def test_representation_round_trip_reproduces_world_positions() -> None:
    p = synthetic_motion(40, 3)
    f = features_from_positions(p, 30.0)
    back = world_from_features(f.directions, f.root, f.yaw, f.lengths_m, 30.0, f.start_m[:2])
    assert np.max(np.abs(back - p)) < 1e-9


def test_heading_ignores_shoulders_swapped_left_for_right() -> None:
    """A body turned to 30°: its heading is 30° from hips and shoulders together; with its arms
    swapped (a pose estimator's left/right confusion), the shoulder line points against the hip
    line and the heading still reads 30° (summed, the wider shoulders would turn it to 210°)."""
    j = {name: i for i, name in enumerate(CANONICAL_JOINTS)}
    p = np.zeros((18, 3))
    p[j["left_hip"]], p[j["right_hip"]] = (0.0, 0.1, 0.9), (0.0, -0.1, 0.9)
    p[j["left_shoulder"]], p[j["right_shoulder"]] = (0.0, 0.18, 1.4), (0.0, -0.18, 1.4)
    yaw = np.radians(30.0)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    turned = p @ rot.T
    swapped = turned.copy()
    swapped[[j["left_shoulder"], j["right_shoulder"]]] = turned[[j["right_shoulder"], j["left_shoulder"]]]
    assert np.degrees(heading_yaw(np.stack([turned, swapped]), smooth=1)) == pytest.approx([30.0, 30.0], abs=1e-9)


def test_decoder_output_bone_lengths_follow_target_lengths() -> None:
    model = create_model(dataclasses.replace(TINY, seed=1))
    z = torch.randn(2, 4, 18, 8, generator=torch.Generator().manual_seed(0))
    l1 = torch.rand(2, 17, generator=torch.Generator().manual_seed(1)) * 0.3 + 0.05
    l2 = l1 * torch.linspace(0.5, 1.5, 17)
    for lengths in (l1, l2):
        x = model.decoder(z, lengths)
        assert x.shape == (2, 32, 18, 3)
        got = torch.linalg.norm(bone_vectors(x), dim=-1)
        assert torch.allclose(got, lengths[:, None, :].expand_as(got), atol=1e-5)
    assert not torch.allclose(model.decoder(z, l1), model.decoder(z, l2))


def test_synthetic_bodies_keep_left_right_symmetry_and_range() -> None:
    rng = np.random.default_rng(0)
    base = np.ones((50, 17))
    b = sample_bodies(rng, base, (0.8, 1.2))
    assert b.min() >= 0.8 and b.max() <= 1.2
    assert np.allclose(b[:, 0], b[:, 4]) and np.allclose(b[:, 13], b[:, 16])
    assert not np.allclose(b[:, 1], b[:, 2])


def test_mean_joint_distance_is_euclidean_per_joint() -> None:
    x = torch.zeros(1, 1, 2, 3)
    y = torch.tensor([[[[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]]]])
    assert float(losses.mean_joint_distance(x, y)) == pytest.approx(3.0)  # (5 + 1) / 2, not per coordinate
    assert float(losses.lsgan_discriminator(torch.ones(3), torch.zeros(3))) == 0.0
    assert float(losses.lsgan_generator(torch.zeros(4))) == pytest.approx(0.5)


# ---------------------------------------------------------------- training


@pytest.mark.parametrize("method,term", [("unit", "rec"), ("cyclegan", "cycle")])
def test_a_few_training_steps_lower_the_losses(method: str, term: str) -> None:
    torch.set_num_threads(1)
    # Clean inputs, constant rate: 40 steps of plain reconstruction must learn something.
    cfg = dataclasses.replace(TINY, method=method, lr=3e-3, seed=0, lr_schedule="constant",
                              augment=AugmentConfig(mirror=False, corrupt_fraction=0.0))
    data = tiny_data(cfg)
    model = create_model(cfg)
    opt_g, opt_d = make_optimizers(model, cfg)
    vals = [train_step(model, cfg, opt_g, opt_d, data, s) for s in range(40)]
    first = np.mean([v[term] for v in vals[:5]])
    last = np.mean([v[term] for v in vals[-5:]])
    assert last < 0.5 * first
    assert np.mean([v["loss_g"] for v in vals[-5:]]) < np.mean([v["loss_g"] for v in vals[:5]])


def test_training_is_repeatable_and_resume_continues_exactly(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    # A constant learning rate: the cosine schedule's horizon is ``steps``, which this resume extends.
    cfg = dataclasses.replace(TINY, lr_schedule="constant")
    data = tiny_data(cfg)
    a = train(cfg, data, tmp_path / "a")
    b_half = train(dataclasses.replace(cfg, steps=3), data, tmp_path / "b")
    assert b_half.steps == 3
    b = train(cfg, data, tmp_path / "b", resume=True)
    assert a.steps == b.steps == 6
    wa = load_model(tmp_path / "a").model.state_dict()
    wb = load_model(tmp_path / "b").model.state_dict()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
    for name in ("config.json", "model.pt", "split.json", "training.csv", "training.png"):
        assert (tmp_path / "a" / name).is_file()
    split = json.loads((tmp_path / "a" / "split.json").read_text())
    assert split["heldout"] == ["held"] and "held" not in split["train"]


# ---------------------------------------------------------------- checkpoints


@pytest.fixture()
def saved(tmp_path: Path) -> Path:
    model = create_model(TINY)
    return save_model(tmp_path / "m", model, tuple(np.linspace(0.1, 0.3, 17)), {"note": "test"})


def test_save_load_round_trip(saved: Path) -> None:
    loaded = load_model(saved)
    fresh = create_model(TINY)
    assert loaded.config == TINY
    x = torch.randn(1, 16, 18, 3, generator=torch.Generator().manual_seed(0))
    l = torch.full((1, 17), 0.1)
    assert torch.equal(loaded.model.translate(x, l), fresh.eval().translate(x, l))
    assert loaded.meta == {"note": "test"}
    assert load_model(saved / "config.json").config == TINY


def test_corrupt_checkpoint_is_refused(saved: Path) -> None:
    w = saved / WEIGHTS_FILE
    w.write_bytes(w.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="SHA-256"):
        load_model(saved)


def _rehash(directory: Path) -> None:
    import hashlib

    doc = json.loads((directory / "config.json").read_text())
    doc["weights_sha256"] = hashlib.sha256((directory / WEIGHTS_FILE).read_bytes()).hexdigest()
    (directory / "config.json").write_text(json.dumps(doc))


def test_foreign_checkpoints_are_refused(saved: Path, tmp_path: Path) -> None:
    # a pickle with an arbitrary object: torch.load(weights_only=True) must refuse it
    torch.save({"x": fractions.Fraction(1, 3)}, saved / WEIGHTS_FILE)
    _rehash(saved)
    with pytest.raises(CheckpointError, match="not a tensor-only"):
        load_model(saved)
    # not a torch file at all
    (saved / WEIGHTS_FILE).write_bytes(b"hello, not a checkpoint")
    _rehash(saved)
    with pytest.raises(CheckpointError):
        load_model(saved)
    # weights of another architecture
    other = create_model(dataclasses.replace(TINY, channels=(4, 6, 10)))
    torch.save(other.state_dict(), saved / WEIGHTS_FILE)
    _rehash(saved)
    with pytest.raises(CheckpointError, match="do not match"):
        load_model(saved)
    # a config.json of something else
    (saved / "config.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(CheckpointError, match="format"):
        load_model(saved)
    (saved / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="JSON"):
        load_model(saved)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CheckpointError, match="config.json"):
        load_model(empty)


def test_config_json_rejects_unknown_and_ill_typed_fields() -> None:
    d = TINY.to_dict()
    assert LearnConfig.from_dict(json.loads(json.dumps(d))) == TINY
    with pytest.raises(CheckpointError, match="unknown"):
        LearnConfig.from_dict({**d, "evil": 1})
    with pytest.raises(CheckpointError, match="steps"):
        LearnConfig.from_dict({**d, "steps": "many"})
    with pytest.raises(CheckpointError, match="method"):
        LearnConfig.from_dict({**d, "method": "gan"})


# ---------------------------------------------------------------- evaluation and the prior


def test_protocol_table_rotation_copy_is_exact_and_position_copy_is_not() -> None:
    data = tiny_data(TINY)
    model = create_model(TINY).eval()
    table = protocol_table({"UNIT": model}, data.train_positions, data.heldout, data.robot_lengths_m, "robot",
                           window=16)
    rows = {r.method: r for r in table.rows}
    assert rows["rotation copy"].retarget_bodies_mm == 0.0 and rows["rotation copy"].retarget_robot_mm == 0.0
    assert rows["position copy"].retarget_robot_mm > 10.0
    assert rows["UNIT"].reconstruction_heldout_mm > 0.0
    assert "| UNIT |" in table.to_markdown()




def test_learned_prior_handles_any_length_and_follows_robot_bones(talos, tmp_path: Path) -> None:
    from wbr.learn.features import body_scale_m as h_of
    from wbr.priors.learned import LearnedPrior
    from wbr.robot.kinematics import rest_keypoints
    from wbr.skeleton import bone_lengths
    from wbr.types import Contacts, HumanClip

    cfg = dataclasses.replace(TINY, robot="talos")
    rest_l = bone_lengths(rest_keypoints(talos))
    path = save_model(tmp_path / "talos_tiny", create_model(cfg), tuple(rest_l / h_of(rest_l)))
    for t in (37, 64):
        clip = HumanClip(synthetic_motion(t, 5), CANONICAL_JOINTS, np.array(CANONICAL_PARENTS), 30.0, "canonical")
        contacts = Contacts(np.ones(t, bool), np.ones(t, bool))
        targets = LearnedPrior(path)(clip, talos, contacts)
        assert targets.positions.shape == (t, 18, 3)
        assert np.all(np.isfinite(targets.positions))
        assert np.allclose(bone_lengths(targets.positions), rest_l[None], atol=1e-4)
    wrong = save_model(tmp_path / "g1_tiny", create_model(dataclasses.replace(TINY, robot="g1")), tuple(rest_l))
    with pytest.raises(CheckpointError, match="g1"):
        LearnedPrior(wrong)(clip, talos, contacts)


def test_non_learned_priors_do_not_import_torch() -> None:
    code = (
        "import sys; from wbr.priors import get_prior; get_prior('rotation-copy'); get_prior('ik-only'); "
        "import wbr.cli; print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_train_command_end_to_end(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from wbr.cli import cli
    from wbr.io.clip_npz import save_clip_npz
    from wbr.types import HumanClip

    corpus = tmp_path / "corpus"
    for i in range(4):
        clip = HumanClip(synthetic_motion(40, i), CANONICAL_JOINTS, np.array(CANONICAL_PARENTS), 30.0, "canonical")
        save_clip_npz(clip, corpus / f"c{i}.npz")
    out = tmp_path / "models" / "talos_unit"
    args = ["train", "--data", str(corpus), "--robot", "talos", "--method", "unit", "-o", str(out), "--steps", "2",
            "--channels", "4,6,8", "--window", "16", "--batch-size", "4", "--threads", "1", "--cache-dir", str(tmp_path / "cache"), "--no-progress"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "| UNIT |" in result.output
    for name in ("config.json", "model.pt", "split.json", "training.csv", "training.png", "card.md"):
        assert (out / name).is_file(), name
    bad = CliRunner().invoke(cli, ["train", "--data", str(corpus), "--robot", "talos", "-o", str(tmp_path / "empty"),
                                   "--evaluate-only", "--cache-dir", str(tmp_path / "cache"), "--no-progress"])
    assert bad.exit_code == 2 and "CheckpointError" not in bad.output and "config.json" in bad.output


def test_a_checkpoint_loads_once_per_process_until_it_changes_on_disk(talos, tmp_path: Path) -> None:
    """Many clips through the learned prior (a batch, an evaluation) load its checkpoint once; a
    checkpoint saved again at the same path is loaded again (other weights, other targets)."""
    from wbr.learn.features import body_scale_m as h_of
    from wbr.priors import learned
    from wbr.robot.kinematics import rest_keypoints
    from wbr.skeleton import bone_lengths
    from wbr.types import Contacts, HumanClip

    cfg = dataclasses.replace(TINY, robot="talos")
    rest_l = tuple(bone_lengths(rest_keypoints(talos)) / h_of(bone_lengths(rest_keypoints(talos))))
    path = save_model(tmp_path / "m", create_model(cfg), rest_l)
    clip = HumanClip(synthetic_motion(40, 5), CANONICAL_JOINTS, np.array(CANONICAL_PARENTS), 30.0, "canonical")
    contacts = Contacts(np.ones(40, bool), np.ones(40, bool))
    first = get_prior("learned", str(path))(clip, talos, contacts).positions
    loaded = learned._LOADED[learned._checkpoint_key(path)]
    again = get_prior("learned", str(path))(clip, talos, contacts).positions
    assert learned._LOADED[learned._checkpoint_key(path)] is loaded  # not loaded again
    np.testing.assert_array_equal(first, again)
    other = create_model(cfg)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(0.05)
    save_model(path, other, rest_l)  # other weights, same path
    changed = get_prior("learned", str(path))(clip, talos, contacts).positions
    assert learned._LOADED[learned._checkpoint_key(path)] is not loaded
    assert not np.array_equal(first, changed)
