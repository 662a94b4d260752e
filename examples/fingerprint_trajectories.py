"""Fingerprints of every shipped-clip trajectory, to check that a refactor changes no result.

    python examples/fingerprint_trajectories.py -o before.json            # on the old commit
    python examples/fingerprint_trajectories.py -o after.json --compare before.json
    python examples/fingerprint_trajectories.py -o c.json --bvh $WBR_MOCAP_DIR/cmu/02_01.bvh --fps 30 --seconds 6

Solves each clip of ``examples/clips`` on TALOS and G1 with the static, zmp and centroidal balance, per frame
(``--refine none``) and with the default refinement (``--refine sqp``), through ``solve_clip`` (what
``wbr solve`` runs), and writes one SHA-256 per run over every array of the trajectory (the solve
time excepted) and its relaxation reports. ``--compare`` lists the runs whose fingerprint differs
and exits 1 if any does. The solver is chaotic: a change of the last bit anywhere shows here.
``--bvh`` fingerprints corpus clips instead (imported with the default presets, resampled to
``--fps`` and cut to their first ``--seconds``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CLIPS = ("walk", "gesture", "dance", "leap")
ROBOTS = ("talos", "g1")
BALANCES = ("static", "zmp", "centroidal")
REFINES = ("none", "sqp")


def fingerprint(traj: object) -> str:
    """SHA-256 over the trajectory's arrays (``wall_time_s`` left out) and its relaxations."""
    h = hashlib.sha256()
    for name in ("root_pos", "root_quat_xyzw", "dof_pos", "keypoints", "targets", "contacts"):
        a = np.ascontiguousarray(getattr(traj, name))
        h.update(name.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    for r in getattr(traj, "relaxations", ()):
        h.update(f"{r.frame}:{r.constraint};".encode())
    return h.hexdigest()


def _run(job: tuple[str, str, str, float, float]) -> dict[str, str]:
    clip_name, robot, balance, fps, seconds = job
    from wbr.io.load import load_clip
    from wbr.pipeline import solve_clip

    if clip_name.endswith(".bvh"):
        from wbr.io.resample import resample_clip

        clip = load_clip(clip_name)
        if fps > 0:
            clip = resample_clip(clip, fps)
        if seconds > 0 and clip.num_frames > int(seconds * clip.fps):
            import dataclasses

            clip = dataclasses.replace(clip, positions=clip.positions[: int(seconds * clip.fps)])
        clip_name = Path(clip_name).stem
    else:
        clip = load_clip(str(ROOT / "examples" / "clips" / f"{clip_name}.npz"))
    out = {}
    for refine in REFINES:
        traj = solve_clip(clip, robot, balance=balance, refine=refine)
        out[f"{clip_name}/{robot}/{balance}/{refine}"] = fingerprint(traj)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", type=Path, required=True, help="JSON file of fingerprints to write")
    parser.add_argument("--compare", type=Path, help="JSON file of earlier fingerprints to compare with")
    parser.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--clips", nargs="*", default=list(CLIPS), help="shipped clip names")
    parser.add_argument("--bvh", nargs="*", default=[], help="corpus BVH files instead of the shipped clips")
    parser.add_argument("--fps", type=float, default=30.0, help="with --bvh: resample to this rate (0: keep)")
    parser.add_argument("--seconds", type=float, default=6.0, help="with --bvh: first seconds (0: whole)")
    args = parser.parse_args()
    clips = [str(Path(p).resolve()) for p in args.bvh] or args.clips
    jobs = [(c, r, b, args.fps, args.seconds) for c in clips for r in ROBOTS for b in BALANCES]
    prints: dict[str, str] = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for result in pool.map(_run, jobs):
            prints.update(result)
            for k, v in result.items():
                print(k, v[:16], flush=True)
    args.output.write_text(json.dumps(dict(sorted(prints.items())), indent=1) + "\n")
    if args.compare is None:
        return 0
    before = json.loads(args.compare.read_text())
    differ = [k for k in sorted(prints) if before.get(k) != prints[k]]
    for k in differ:
        print("DIFFERS:", k)
    print(f"{len(prints) - len(differ)} of {len(prints)} runs bit-identical")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
