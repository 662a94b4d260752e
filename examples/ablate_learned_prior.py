"""Ablations of the learned prior: train variants of one config for the same steps, measure each.

Run from the repository root:

    python examples/ablate_learned_prior.py [CMU_DIR] --robot talos --steps 600 \\
        --variant base:lr_schedule=constant,augment.corrupt_fraction=0,augment.mirror=false \\
        --variant cosine:augment.corrupt_fraction=0,augment.mirror=false --variant default: -o out/ablate

Each ``--variant NAME:KEY=VALUE,...`` changes ``LearnConfig`` fields of the defaults (``augment.X``
for ``AugmentConfig`` fields; tuples as ``16/32/64``). Every variant trains with one torch thread
from the same seed on the same data (CMU_DIR defaults to $WBR_MOCAP_DIR/cmu; the robot windows come
from the default pipeline and are cached in out/cache) and is measured on the held-out clips:
root-relative reconstruction and retargeting to the robot's body (the published protocol, mm) and
the denoising table (root-relative error on the robot's body from corrupted windows against the
clean motion, mm, `wbr.learn.evaluate.denoising_table`), with seconds per step. Writes
``<out>/<NAME>/`` (the model) and ``<out>/<NAME>.json`` (the numbers) and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import torch
from mocap_corpus import mocap_dir

from wbr.learn.config import LearnConfig
from wbr.learn.evaluate import denoising_table, protocol_table
from wbr.learn.train import prepare_data, train


def _value(text: str) -> Any:
    if "/" in text:
        return tuple(int(v) for v in text.split("/"))
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def variant_config(base: LearnConfig, spec: str) -> tuple[str, LearnConfig]:
    """``NAME:KEY=VALUE,...`` -> (NAME, the config with those fields replaced)."""
    name, _, body = spec.partition(":")
    top: dict[str, Any] = {}
    aug: dict[str, Any] = {}
    for item in filter(None, body.split(",")):
        key, _, val = item.partition("=")
        if key.startswith("augment."):
            aug[key.removeprefix("augment.")] = _value(val)
        else:
            top[key] = _value(val)
    cfg = dataclasses.replace(base, **top)
    if aug:
        cfg = dataclasses.replace(cfg, augment=dataclasses.replace(cfg.augment, **aug))
    return name, cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", nargs="?", default=None, help="CMU clip directory (default $WBR_MOCAP_DIR/cmu)")
    ap.add_argument("--robot", default="talos")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--variant", action="append", required=True, help="NAME:KEY=VALUE,... (repeatable)")
    ap.add_argument("-o", "--out", type=Path, default=Path("out/ablate"))
    ap.add_argument("--cache-dir", type=Path, default=Path("out/cache"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    data_dir = mocap_dir(args.data, "cmu")
    base = LearnConfig(robot=args.robot, steps=args.steps, checkpoint_every=max(args.steps, 1))
    rows = []
    data = None
    for spec in args.variant:
        name, cfg = variant_config(base, spec)
        if data is None:
            data = prepare_data(cfg, data_dir, args.cache_dir)
        t0 = time.perf_counter()
        result = train(cfg, data, args.out / name)
        seconds = time.perf_counter() - t0
        model = {name: _loaded(args.out / name)}
        proto = protocol_table(model, data.train_positions, data.heldout, data.robot_lengths_m, cfg.robot,
                               window=cfg.window, fps=cfg.fps, bone_scale=cfg.bone_scale)
        pose = {r.method: r for r in proto.pose_rows}[name]
        den = denoising_table(model, data.heldout, data.robot_lengths_m, cfg.robot, window=cfg.window, fps=cfg.fps)
        row = {
            "variant": name, "spec": spec, "steps": result.steps, "s_per_step": seconds / max(result.steps, 1),
            "rec_heldout_mm": pose.reconstruction_heldout_mm, "retarget_robot_mm": pose.retarget_robot_mm,
            "denoise_mm": den.errors[name], "copy_mm": den.errors["rotation copy"],
        }
        (args.out / f"{name}.json").write_text(json.dumps(row, indent=2) + "\n")
        rows.append(row)
        print(json.dumps(row), flush=True)
    presets = list(rows[0]["denoise_mm"])
    print("| variant | s/step | reconstruction held-out | retarget to robot | " + " | ".join(presets) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(presets))
    print("| rotation copy | | 0 | 0 | " + " | ".join(f"{rows[0]['copy_mm'][p]:.1f}" for p in presets) + " |")
    for r in rows:
        print(f"| {r['variant']} | {r['s_per_step']:.2f} | {r['rec_heldout_mm']:.1f} | {r['retarget_robot_mm']:.1f} | "
              + " | ".join(f"{r['denoise_mm'][p]:.1f}" for p in presets) + " |")


def _loaded(path: Path) -> Any:
    from wbr.learn.checkpoint import load_model

    return load_model(path).model


if __name__ == "__main__":
    main()
