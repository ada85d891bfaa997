"""The phases of `smartwing build` of the default wing against a git revision's, interleaved
(issue 32, item 1): wall and CPU time of each step the build reports (builder.fmi.build's
progress lines), for

* ``before``: the source tree of --rev (``git archive``), its own fresh caches;
* ``before_warm``: the same tree, the caches of its previous run (the phases of a warm
  build before and after compare without the reduction's cache);
* ``cold``: the tree of --after-rev (default HEAD, so that edits during the run do not
  count), fresh caches (no reduction or FMU binary cached: a first build);
* ``warm``: the same tree, the caches of its previous run (the reduction read back from
  disk, the FMU binaries from the binary cache).

Each run is a fresh process (``python -c`` with the tree on sys.path); the three paths
alternate --repeat times, so that they see the same load on a shared VM.  CPU time
(process_time, every thread) is the figure less disturbed by other jobs; the minimum over
the repeats is reported for both.

    python benchmarks/build_phases.py [--rev 3836cf3] [--after-rev HEAD] [--repeat 2] [--keep DIR]
        # writes benchmarks/results/build_phases.json (about 2 min a repeat, quiet)
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DRIVER = r"""
import json, sys, time
from builder import config
from builder.fmi.build import build
marks = []
def progress(msg):
    if msg.startswith("[") and msg.rstrip().endswith("..."):
        marks.append((msg.split("]", 1)[1].strip(" ."), time.perf_counter(), time.process_time()))
t0, c0 = time.perf_counter(), time.process_time()
build(config.load_default(), sys.argv[1], progress=progress)
marks.append(("end", time.perf_counter(), time.process_time()))
out = {"total": {"wall_s": marks[-1][1] - t0, "cpu_s": marks[-1][2] - c0}}
for (label, w, c), (_, w2, c2) in zip(marks, marks[1:]):
    out[label] = {"wall_s": w2 - w, "cpu_s": c2 - c}
print("PHASES " + json.dumps(out))
"""


def run(tree: Path, cache: Path, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), SMARTWING_CACHE=str(cache))
    env.pop("SMARTWING_SPARSE_SOLVER", None)
    p = subprocess.run([sys.executable, "-c", DRIVER, str(out)], capture_output=True, text=True, env=env, cwd=tree)
    if p.returncode != 0:
        raise RuntimeError(f"build in {tree} failed: {p.stderr[-1500:]}")
    line = next(x for x in p.stdout.splitlines() if x.startswith("PHASES "))
    return json.loads(line[7:])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="3836cf3", help="the revision of the 'before' path")
    ap.add_argument("--after-rev", default="HEAD", help="the revision of the 'cold' and 'warm' paths")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--keep", help="copy each path's last build folder here (to compare the outputs)")
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {"before": [], "before_warm": [], "cold": [], "warm": []}
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        trees = {}
        for name, rev in (("before", args.rev), ("after", args.after_rev)):
            trees[name] = tmp / f"{name}_tree"
            trees[name].mkdir()
            tar = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev, "builder", "fmu_src"],
                                 capture_output=True, check=True).stdout
            with tarfile.open(fileobj=io.BytesIO(tar)) as t:
                t.extractall(trees[name], filter="data") if hasattr(tarfile, "data_filter") else \
                    t.extractall(trees[name])
        old, new = trees["before"], trees["after"]
        for i in range(args.repeat):
            for path, tree, cache in (("before", old, f"cache_before_{i}"), ("before_warm", old, f"cache_before_{i}"),
                                      ("cold", new, f"cache_{i}"), ("warm", new, f"cache_{i}")):
                runs[path].append(run(tree, tmp / cache, tmp / f"out_{path}"))
            for path, r in runs.items():
                print(f"{path:11s} run {i + 1}: " + ", ".join(f"{k[:28]} {v['wall_s']:.1f}/{v['cpu_s']:.1f}"
                                                          for k, v in r[-1].items()), flush=True)
        if args.keep:
            import shutil
            for path in runs:
                shutil.copytree(tmp / f"out_{path}", Path(args.keep) / path, dirs_exist_ok=True)
    phases = list(runs["before"][0])
    table = {p: {path: {m: min(r[p][m] for r in rs if p in r) for m in ("wall_s", "cpu_s")}
                 for path, rs in runs.items()} for p in phases}
    print(f"\n{'phase (min over repeats, wall / cpu s)':62s} " + " ".join(f"{k:>13s}" for k in runs))
    for p, row in table.items():
        print(f"{p[:62]:62s} " + " ".join(f"{row[k]['wall_s']:6.1f}/{row[k]['cpu_s']:5.1f}" for k in runs))
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    res = {"environment": {"python": platform.python_version(), "cpus": os.cpu_count(), "load_average_at_end": load},
           "before_revision": args.rev, "after_revision": args.after_rev, "table": table, "runs": runs}
    dest = ROOT / "benchmarks" / "results" / "build_phases.json"
    dest.write_text(json.dumps(res, indent=1) + "\n")
    print(f"written {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
