"""The study runner on Dask: a LocalCluster of N single-threaded workers or the cluster at
a scheduler address (one Client code path), rows appended as they finish and matched by
case hash on a restart, the results table (parquet and CSV) and the progress bar."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from .cases import case_hash, nominal_fmus, run_case
from .plots import plot_study
from .spec import Study, StudyError, _configure
from ..control.robustness import nominal_controller


ROWS_FILE, PARQUET_FILE, CSV_FILE = "rows.jsonl", "results.parquet", "results.csv"


SCHEDULER_TIMEOUT_S = 30
"""How long a --scheduler address may take to answer [s]."""


def _tasks(study: Study, nominal: dict | None, controller_fmu: str | None) -> list[dict]:
    settings = {"mode": study.mode, "flutter_points": study.flutter_points, "cosimulate": study.cosimulate,
                "nominal_hash": nominal["hash"] if nominal else None}
    tasks = []
    for i, values in enumerate(study.cases):
        source = f"{Path(study.source).name}: case {i}"
        cfg = _configure(study.base_raw, values, source)
        tasks.append({"index": i, "values": values, "base_raw": study.base_raw, "source": source,
                      "hash": case_hash(cfg, settings), "mode": study.mode, "flutter_points": study.flutter_points,
                      "nominal": nominal, "controller_fmu": controller_fmu})
    return tasks


def read_rows(out_dir: Path) -> dict[str, dict]:
    """The rows already computed (by case hash); a line cut off by a kill is skipped."""
    path = Path(out_dir) / ROWS_FILE
    rows = {}
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            rows[row["hash"]] = row
    return rows


def _client(workers: int, scheduler: str | None, memory_limit="auto"):
    """(client, cluster): the cluster at `scheduler`, or a LocalCluster of `workers`
    single-threaded processes (BLAS held to one thread each, so N workers use N cores)
    with memory_limit each (distributed's "auto": the machine's memory / workers)."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except Exception as exc:
            raise StudyError(f"--scheduler {scheduler}: no Dask scheduler answered ({type(exc).__name__}: {exc})") \
                from None
    import dask
    one = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    try:
        # env goes to each worker's Nanny: the worker process starts with it.  Not distributed's
        # MALLOC_TRIM_THRESHOLD_ = 65536: any fixed threshold turns off glibc's dynamic mmap
        # threshold, every array over 128 kB is then a fresh mmap, and a design point of the
        # envelope map takes 65 % longer (4.7 s against 2.8 s in one process: benchmarks/
        # envelope_map.py); the worker keeps glibc's default instead.
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=40, env=one, memory_limit=memory_limit)
    except Exception as exc:
        raise StudyError(f"the Dask LocalCluster of {workers} workers did not start ({type(exc).__name__}: {exc})") \
            from None
    return Client(cluster), cluster


def dask_mapper(workers: int = 2, scheduler: str | None = None, memory_limit="auto"):
    """A mapper(fn, shared, items, progress) for builder.control.envelope (and any list of
    independent tasks): `shared` is sent to every worker once (scattered), each item is one
    task, results in item order; progress(done, total) as they finish.  The cluster is
    _client's (a LocalCluster of `workers` single-threaded processes, or `scheduler`)."""
    def mapper(fn, shared, items, progress=None):
        from distributed import as_completed
        client, cluster = _client(workers, scheduler, memory_limit)
        try:
            sent = client.scatter(shared, broadcast=True)
            futures = [client.submit(fn, sent, item, pure=False) for item in items]
            where = {f.key: k for k, f in enumerate(futures)}
            out = [None] * len(items)
            for done, fut in enumerate(as_completed(futures), 1):
                out[where[fut.key]] = fut.result()
                if progress is not None:
                    progress(done, len(items))
            return out
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return mapper


def run_study(study: Study, out_dir, workers: int = 2, scheduler: str | None = None, progress=None,
              serial: bool = False, memory_limit="auto") -> list[dict]:
    """Run the cases that out_dir does not hold yet, on Dask (or in this process with
    serial = True), and write the table and the plots.  progress(done, failed, total,
    eta_s) after each row; memory_limit: of each LocalCluster worker ("auto", bytes or
    "4GiB").  Returns the rows in case order."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = controller_fmu = None
    if study.mode == "robustness":
        base = _configure(study.base_raw, {}, f"{Path(study.source).name}: the base case")
        nominal = nominal_controller(base)
        if study.cosimulate:
            controller_fmu = str(nominal_fmus(base, out))
    tasks = _tasks(study, nominal, controller_fmu)
    done = read_rows(out)
    todo = [t for t in tasks if t["hash"] not in done]
    total, t0 = len(tasks), time.perf_counter()
    counts = {"done": total - len(todo), "failed": sum(1 for t in tasks if t["hash"] in done and
                                                       done[t["hash"]]["error"])}
    start_done = counts["done"]

    def record(row, fh):
        fh.write(json.dumps(row, default=_json_default) + "\n")
        fh.flush()
        done[row["hash"]] = row
        counts["done"] += 1
        counts["failed"] += bool(row["error"])
        if progress is not None:
            rate = (counts["done"] - start_done) / max(time.perf_counter() - t0, 1e-9)
            progress(counts["done"], counts["failed"], total, (total - counts["done"]) / rate if rate else math.nan)

    if progress is not None:
        progress(counts["done"], counts["failed"], total, math.nan)
    rows_path = out / ROWS_FILE
    cut = rows_path.is_file() and rows_path.stat().st_size > 0 and not rows_path.read_bytes().endswith(b"\n")
    with open(rows_path, "a", encoding="utf-8") as fh:
        if cut:                                  # a line cut off by a kill: end it, it is skipped when read
            fh.write("\n")
        if serial or not todo:
            for t in todo:
                record(run_case(t), fh)
        else:
            from distributed import as_completed
            client, cluster = _client(workers, scheduler, memory_limit)
            try:
                futures = {client.submit(run_case, t, key=f"smartwing-case-{t['hash']}", pure=False): t
                           for t in todo}
                for fut in as_completed(futures):
                    t = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as exc:       # a worker that died with the case
                        row = {"index": t["index"], "hash": t["hash"], **t["values"],
                               "error": f"worker lost: {type(exc).__name__}: {exc}"[:2000], "wall_s": math.nan}
                    record(row, fh)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    rows = [done[t["hash"]] for t in tasks]
    write_table(rows, study, out)
    plot_study(rows, study, out, nominal)
    return rows


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    return str(x)


def columns(rows: list[dict], study: Study) -> list[str]:
    """index, hash, the varied fields, then every output (first seen order), error,
    wall_s, worker."""
    head = ["index", "hash", *study.fields]
    tail = ["error", "wall_s", "worker"]
    out = list(head)
    for r in rows:
        for k in r:
            if k not in out and k not in tail:
                out.append(k)
    return out + tail


def write_table(rows: list[dict], study: Study, out: Path) -> tuple[Path, Path]:
    """results.parquet (pyarrow) and results.csv: one row per case, in case order."""
    import csv

    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = columns(rows, study)
    table = {c: [r.get(c) for r in rows] for c in cols}
    for c, vals in table.items():               # one type per column: floats (NaN for missing) or str/bool
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            table[c] = [math.nan if v is None else float(v) if c not in ("index", "free_dof",
                                                                          "higher_order_modes") else v
                        for v in vals]
    pq.write_table(pa.table(table), out / PARQUET_FILE)
    with open(out / CSV_FILE, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    return out / PARQUET_FILE, out / CSV_FILE


def read_table(out_dir) -> list[dict]:
    """The rows of results.parquet (for scripts and tests)."""
    import pyarrow.parquet as pq
    return pq.read_table(Path(out_dir) / PARQUET_FILE).to_pylist()


def progress_bar(stream=sys.stderr):
    """progress(done, failed, total, eta_s) printing a one-line bar (redrawn on a
    terminal, one line per 10 % otherwise)."""
    state = {"last": -1}

    def show(done, failed, total, eta):
        frac = done / total if total else 1.0
        tty = stream.isatty()
        if not tty and int(frac * 10) == state["last"] and done != total:
            return
        state["last"] = int(frac * 10)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        left = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        line = f"[{bar}] {done}/{total} cases, {failed} failed, about {left} left"
        stream.write(("\r" + line) if tty else line + "\n")
        if tty and done == total:
            stream.write("\n")
        stream.flush()
    return show
