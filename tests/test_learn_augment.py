"""Training-time augmentation of the learned prior and the denoising evaluation (wbr.learn.augment, evaluate)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from test_learn import TINY, synthetic_motion, tiny_data

from wbr.learn.augment import human_batch, mirror_permutation, mirror_positions
from wbr.learn.config import AugmentConfig, LearnConfig
from wbr.learn.evaluate import denoising_table
from wbr.learn.model import bone_vectors, create_model
from wbr.skeleton import CANONICAL_JOINTS, JOINT_INDEX


def test_mirror_exchanges_sides_and_is_an_involution() -> None:
    perm = mirror_permutation()
    assert CANONICAL_JOINTS[perm[JOINT_INDEX["left_wrist"]]] == "right_wrist"
    assert perm[JOINT_INDEX["spine"]] == JOINT_INDEX["spine"]
    p = synthetic_motion(20, 0)
    m = mirror_positions(p)
    assert np.allclose(m[:, JOINT_INDEX["left_ankle"], 1], -p[:, JOINT_INDEX["right_ankle"], 1])
    assert np.allclose(m[:, JOINT_INDEX["left_ankle"], [0, 2]], p[:, JOINT_INDEX["right_ankle"], [0, 2]])
    assert np.array_equal(mirror_positions(m), p)


def _batch(config: AugmentConfig, seed: int = 0):  # type: ignore[no-untyped-def]
    data = tiny_data(TINY)
    rng = np.random.default_rng(seed)
    idx = np.arange(len(data.human))
    return data, human_batch(rng, data.human_positions, data.human.clip_index[idx], data.human.start[idx],
                             data.human.lengths_m[idx], TINY.window, 30.0, (0.8, 1.2), config)


def test_clean_batch_reads_its_target_and_keeps_the_synthetic_bones() -> None:
    _, b = _batch(AugmentConfig(mirror=False, corrupt_fraction=0.0))
    assert torch.allclose(b.x_input, b.x_target, atol=1e-5)
    got = torch.linalg.norm(bone_vectors(b.x_target), dim=-1)
    assert torch.allclose(got, b.lengths[:, None, :].expand_as(got), atol=1e-5)


def test_corrupted_batch_differs_from_its_clean_target_by_the_jitter() -> None:
    cfg = AugmentConfig(mirror=False, corrupt_fraction=1.0, jitter_max_m=0.05, missing_max=0.0, swap_prob=0.0,
                        occlusion_prob=0.0)
    _, b = _batch(cfg)
    _, clean = _batch(AugmentConfig(mirror=False, corrupt_fraction=0.0))
    # The target is the same clean motion with or without corruption of the input (same bodies),
    # expressed in the corrupted input's heading, which jitter turns a little: compare what a turn
    # about z keeps, the joints' heights and horizontal distances from the root.
    def invariant(x: torch.Tensor) -> torch.Tensor:
        return torch.cat([x[:, :, 1:, 2:], torch.linalg.norm(x[:, :, 1:, :2], dim=-1, keepdim=True)], dim=-1)

    assert torch.allclose(invariant(b.x_target), invariant(clean.x_target), atol=1e-5)
    assert torch.allclose(b.lengths, clean.lengths)
    diff = (b.x_input - b.x_target)[:, :, 1:].abs().mean()
    assert diff > 0.005  # several mm on a ~1.2 m body scale


def test_augment_config_refuses_bad_values() -> None:
    with pytest.raises(ValueError, match="corrupt_fraction"):
        AugmentConfig(corrupt_fraction=1.5)
    with pytest.raises(ValueError, match="lr_schedule"):
        LearnConfig(lr_schedule="step")


def test_cosine_schedule_goes_from_lr_to_its_final_fraction() -> None:
    cfg = dataclasses.replace(TINY, steps=101, lr=1e-3, lr_final=0.1)
    assert cfg.lr_at(0) == pytest.approx(1e-3)
    assert cfg.lr_at(50) == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5))
    assert cfg.lr_at(100) == pytest.approx(1e-4)
    assert dataclasses.replace(cfg, lr_schedule="constant").lr_at(100) == 1e-3


def test_denoising_table_copy_is_exact_on_clean_input_and_pays_for_jitter() -> None:
    data = tiny_data(TINY)
    held = {"a": synthetic_motion(48, 7)}
    model = create_model(TINY)
    table = denoising_table({"net": model}, held, data.robot_lengths_m, "toy", window=16,
                            presets=("jitter-2.5cm", "swap"))
    copy = table.errors["rotation copy"]
    assert copy["clean"] == pytest.approx(0.0, abs=1e-4)
    assert copy["jitter-2.5cm"] > 10.0  # mm: jittered directions laid on the robot's bones
    assert copy["swap"] > 1.0
    assert set(table.errors["net"]) == {"clean", "jitter-2.5cm", "swap"}
    assert "| rotation copy |" in table.to_markdown()


def test_residual_decoder_with_a_zero_output_layer_is_rotation_copy() -> None:
    from wbr.learn.model import compose

    cfg = dataclasses.replace(TINY, residual=True)
    model = create_model(cfg)
    with torch.no_grad():
        model.decoder.out.weight.zero_()
        model.decoder.out.bias.zero_()
    data = tiny_data(cfg)
    x = compose(torch.as_tensor(data.human.directions[:2]), torch.full((2, 17), 0.1),
                torch.as_tensor(data.human.root[:2]))
    target = torch.as_tensor(data.robot_lengths, dtype=torch.float32)[None].expand(2, -1)
    y = model.translate(x, target)
    dirs = torch.nn.functional.normalize(bone_vectors(x), dim=-1)
    assert torch.allclose(y, compose(dirs, target, x[:, :, 0]), atol=1e-5)
    # Not residual (the checkpoints before the field): the same zero layer gives no motion at all.
    plain = create_model(dataclasses.replace(TINY, residual=False))
    with torch.no_grad():
        plain.decoder.out.weight.zero_()
        plain.decoder.out.bias.zero_()
    assert torch.allclose(plain.translate(x, target), torch.zeros_like(y))


def test_a_config_written_before_residual_existed_loads_as_not_residual() -> None:
    d = LearnConfig(residual=True).to_dict()
    assert LearnConfig.from_dict(d).residual
    del d["residual"]
    assert not LearnConfig.from_dict(d).residual


@pytest.mark.parametrize("robot", ["talos", "g1"])
def test_shipped_model_denoises_a_held_out_clip_better_than_rotation_copy(robot: str) -> None:
    """The shipped model on the shipped dance (CMU 05_02, held out by both models), corrupted with a
    seed training never drew: closer to the clean motion on the robot's bones than copying the
    corrupted clip, and near copying on the clean clip."""
    from pathlib import Path

    from wbr.io.load import load_clip
    from wbr.learn.checkpoint import load_model
    from wbr.priors.learned import default_model_path
    from wbr.robot.kinematics import rest_keypoints
    from wbr.robot.model import load_robot
    from wbr.skeleton import bone_lengths, canonical_positions

    loaded = load_model(default_model_path(robot))
    assert "05_02" in loaded.meta["heldout_clips"]
    clip = load_clip(Path(__file__).resolve().parents[1] / "examples" / "clips" / "dance.npz")
    lengths = np.asarray(bone_lengths(rest_keypoints(load_robot(robot))))
    table = denoising_table({"learned": loaded.model}, {"dance": canonical_positions(clip, "dance")}, lengths, robot,
                            presets=("jitter-1cm", "jitter-2.5cm", "pose-estimator"))
    learned, copy = table.errors["learned"], table.errors["rotation copy"]
    for preset in ("jitter-1cm", "jitter-2.5cm", "pose-estimator"):
        assert learned[preset] < copy[preset], (preset, learned, copy)
    assert learned["clean"] < 25.0  # mm from copying the clean clip
