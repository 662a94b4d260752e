"""Train a small learned prior for TALOS on the CMU clips, evaluate it, retarget one held-out clip.

Run from the repository root:  python examples/train_learned_prior.py [CMU_DIR]  (a few minutes on 2 cores;
CMU_DIR defaults to $WBR_MOCAP_DIR/cmu).
The shipped models were made with the CLI instead:
    wbr train --data /path/to/cmu --robot talos --method unit -o models/talos_unit --steps 2000
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from mocap_corpus import mocap_dir

from wbr.cli.train_cmd import evaluate_and_card
from wbr.io.load import load_clip
from wbr.learn.config import LearnConfig
from wbr.learn.train import prepare_data, train
from wbr.pipeline import solve_clip

data_dir = mocap_dir(sys.argv[1] if len(sys.argv) > 1 else None, "cmu")
out = Path("out/talos_unit_small")
torch.set_num_threads(2)

config = LearnConfig(method="unit", robot="talos", steps=300)
data = prepare_data(config, data_dir, Path("out/cache"))
result = train(config, data, out)
print(f"{result.steps} steps in {result.train_time_s:.0f} s")
print(evaluate_and_card(out, data))

clip_path = data_dir / f"{data.heldout_clips[0]}.bvh"
traj = solve_clip(load_clip(clip_path), "talos", "learned", model_path=str(out))
print(f"{clip_path.name}: {traj.num_frames} frames retargeted with the learned prior")
