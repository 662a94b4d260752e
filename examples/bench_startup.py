"""Start-up of ``wbr solve``: seconds from process start to the per-frame solver's first frame.

    python examples/bench_startup.py                       # G1 and TALOS on the shipped walk, 3 runs each
    python examples/bench_startup.py --robots g1 --repeat 5 --clip examples/clips/dance.npz

Each measurement is a fresh Python process running ``wbr solve CLIP --robot R`` (the console
script's code path: the CLI, the clip, the robot, the prior, the solver set-up) that exits as
soon as the solver has solved the clip's first frame; the time is taken from just before the
process is started, so the interpreter's own start and every import count. Three cache states
per robot (``wbr.robot.cache``):

- ``uncached``: ``WBR_CACHE_DIR=off``, everything built (the path without a cache);
- ``cold``: an empty cache directory (built, then written);
- ``warm``: the same directory again (read back).

With ``--before DIR`` (a checkout of an older wbr, e.g. from ``git archive``), also ``before``:
that code, its own way (what it caches, it caches in a fresh directory).

Prints the median seconds of each state per robot and the ratios to ``uncached``, measured in the
same run (on a shared machine only the ratios compare across runs).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: The child: stop the process when the first frame is solved, then run the CLI as the console script does.
CHILD = """
import os, sys, time
import wbr.solve.frame_solver as fs
step = fs.FrameSolver._step_frame
def first(self, frame, relaxations):
    step(self, frame, relaxations)
    print("WBR_FIRST_FRAME", repr(time.time()), flush=True)
    os._exit(0)
fs.FrameSolver._step_frame = first
from wbr.cli import cli
cli(sys.argv[1:])
"""


def measure(robot: str, clip: Path, cache: str, out_dir: Path, root: Path = ROOT) -> float:
    """Seconds from starting a fresh ``wbr solve`` process (the package from ``root``) to its first solved frame."""
    env = dict(os.environ, WBR_CACHE_DIR=cache)
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = [sys.executable, "-c", CHILD, "solve", str(clip.resolve()), "--robot", robot, "-q", "-o", str(out_dir / f"{robot}.npz")]
    start = time.time()
    # Run from ``root``: ``python -c`` puts the working directory first on sys.path.
    proc = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True, check=False)
    for line in proc.stdout.splitlines():
        if line.startswith("WBR_FIRST_FRAME "):
            return float(line.split()[1]) - start
    raise RuntimeError(f"{robot}: the child reached no first frame (exit {proc.returncode}):\n{proc.stderr[-2000:]}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", nargs="+", default=["g1", "talos"])
    ap.add_argument("--clip", type=Path, default=ROOT / "examples" / "clips" / "walk.npz")
    ap.add_argument("--repeat", type=int, default=3, help="measurements per robot and cache state (median reported)")
    ap.add_argument("--before", type=Path, default=None, help="an older checkout to measure too (its root directory)")
    ap.add_argument("--json", type=Path, default=None, help="also write every measurement here")
    args = ap.parse_args(argv)
    results: dict[str, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory(prefix="wbr-bench-startup-") as tmp:
        work = Path(tmp).resolve()
        for robot in args.robots:
            runs: dict[str, list[float]] = {"uncached": [], "cold": [], "warm": []}
            if args.before is not None:
                runs["before"] = []
            for k in range(args.repeat):
                cache = work / f"cache-{robot}-{k}"
                # Interleaved, so that a change in the machine's load affects every state alike.
                if args.before is not None:
                    runs["before"].append(measure(robot, args.clip, str(work / "before"), work, args.before.resolve()))
                    shutil.rmtree(work / "before", ignore_errors=True)
                runs["uncached"].append(measure(robot, args.clip, "off", work))
                runs["cold"].append(measure(robot, args.clip, str(cache), work))
                runs["warm"].append(measure(robot, args.clip, str(cache), work))
                shutil.rmtree(cache, ignore_errors=True)
            results[robot] = runs
            med = {state: statistics.median(v) for state, v in runs.items()}
            base = med["uncached"]
            cells = [f"{state} {med[state]:6.2f} s ({med[state] / base:4.2f}x)" for state in runs]
            print(f"{robot:6s} " + "   ".join(cells) + f"   [median of {args.repeat}; ratios to uncached]", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
