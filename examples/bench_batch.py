"""Throughput of `wbr batch`: clips per second on every 5th Bandai clip, 1 and 2 workers, local and Ray.

    python examples/bench_batch.py [CORPUS] [--every 5] [--limit N] [--workers 1,2] [--executors local,ray]
                                   [--refine sqp] [-o bench_batch.json]

CORPUS is the Bandai-Namco folder of BVH files, or a folder holding ``bandai-namco-1/``;
default: the WBR_MOCAP_DIR environment variable (the script says so and exits when neither
is given). Each configuration solves the same clips into a fresh OUTDIR; the wall time
includes starting the workers (and their robot loading) but not starting Ray itself, which
is started once beforehand. Peak memory is each worker's peak resident set size, as the
manifest records it. Prints a table and writes the numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from wbr.batch import BatchConfig, SolveOptions, run_batch
from wbr.batch.manifest import OK


def corpus_clips(root: Path, every: int, limit: int | None) -> list[Path]:
    """Every ``every``-th BVH of the Bandai folder (sorted by name), at most ``limit`` of them."""
    folder = root / "bandai-namco-1" if (root / "bandai-namco-1").is_dir() else root
    clips = sorted(folder.glob("*.bvh"))[::every]
    return clips[:limit] if limit else clips


def bench(clips: list[Path], executor: str, workers: int, refine: str) -> dict[str, object]:
    """One configuration: solve ``clips`` into a fresh OUTDIR; throughput and memory."""
    with tempfile.TemporaryDirectory(prefix="wbr_bench_batch_") as tmp:
        listing = Path(tmp) / "clips.txt"
        listing.write_text("".join(f"{p}\n" for p in clips))
        config = BatchConfig(
            (str(listing),), ("talos",), Path(tmp) / "out", SolveOptions(refine=refine),
            workers=workers, executor=executor,
        )
        result = run_batch(config)
    done = [r for r in result.records if r.status == OK]
    per_worker: dict[str, float] = {}
    for r in done:
        per_worker[r.worker] = max(per_worker.get(r.worker, 0.0), r.peak_rss_mb or 0.0)
    return {
        "executor": executor,
        "workers": workers,
        "clips": len(result.records),
        "ok": len(done),
        "frames": sum(r.frames or 0 for r in done),
        "wall_s": result.wall_time_s,
        "clips_per_s": len(done) / result.wall_time_s if result.wall_time_s > 0 else 0.0,
        "task_s_sum": sum(float(r.timings_s.get("total", 0.0)) for r in done),
        "peak_rss_mb_per_worker": sorted(per_worker.values()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("corpus", nargs="?", default=os.environ.get("WBR_MOCAP_DIR"))
    parser.add_argument("--every", type=int, default=5, help="take every N-th clip (default 5)")
    parser.add_argument("--limit", type=int, default=None, help="at most this many clips (a quick check)")
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    parser.add_argument("--executors", default="local,ray", help="comma-separated: local, ray (default both)")
    parser.add_argument("--refine", default="sqp", choices=["none", "sqp", "nlp"], help="as wbr solve (default sqp)")
    parser.add_argument("-o", "--output", default="bench_batch.json", help="JSON results (default bench_batch.json)")
    args = parser.parse_args()
    if not args.corpus or not Path(args.corpus).is_dir():
        print("bench_batch: no corpus (give the Bandai folder, or set WBR_MOCAP_DIR); skipped", file=sys.stderr)
        return 0
    clips = corpus_clips(Path(args.corpus), args.every, args.limit)
    if not clips:
        print(f"bench_batch: no .bvh files in {args.corpus}; skipped", file=sys.stderr)
        return 0
    executors = [e.strip() for e in args.executors.split(",") if e.strip()]
    counts = [int(n) for n in args.workers.split(",")]
    if "ray" in executors:
        try:
            import ray
        except ImportError:
            print("bench_batch: Ray is not installed (pip install 'wbr[ray]'); local only", file=sys.stderr)
            executors = [e for e in executors if e != "ray"]
        else:
            ray.init(num_cpus=max(counts), include_dashboard=False, logging_level="WARNING")
    print(f"{len(clips)} clips (every {args.every}th of {args.corpus}), refine {args.refine}, {os.cpu_count()} CPUs")
    rows = [bench(clips, executor, n, args.refine) for executor in executors for n in counts]
    base = {r["executor"]: r["clips_per_s"] for r in rows if r["workers"] == min(counts)}
    print(f"{'executor':8}  {'workers':>7}  {'ok':>4}  {'wall s':>8}  {'clips/s':>8}  {'speed-up':>8}  peak RSS per worker (MiB)")
    for r in rows:
        first = base[r["executor"]]
        r["speedup"] = r["clips_per_s"] / first if first else None
        rss = ", ".join(f"{m:.0f}" for m in r["peak_rss_mb_per_worker"])
        speedup = f"{r['speedup']:.2f}x" if r["speedup"] else "–"
        print(f"{r['executor']:8}  {r['workers']:>7}  {r['ok']:>4}  {r['wall_s']:>8.1f}  {r['clips_per_s']:>8.3f}  "
              f"{speedup:>8}  {rss}")
    doc = {"corpus": str(args.corpus), "every": args.every, "clips": [str(p) for p in clips],
           "refine": args.refine, "cpus": os.cpu_count(), "results": rows}
    Path(args.output).write_text(json.dumps(doc, indent=2))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
