"""``qh-sandbox sweep STUDY``: run a parameter study (``qhcore.study``) and write its results.

::

    qh-sandbox sweep STUDY.toml [--out PATH.parquet|PATH.csv] [--summary PATH.json]
                     [--png PATH.png] [--serial | --workers N | --scheduler ADDRESS]
                     [--json] [--no-progress]

Execution: the study's tasks run on Dask distributed, by default on a ``LocalCluster`` of
this machine (one worker process per core, one thread each, no dashboard, bound to
127.0.0.1); ``--workers N`` sizes it, ``--scheduler ADDRESS`` uses an existing cluster
(its workers need qh-sandbox installed), ``--serial`` runs in this process without Dask
(the reference). Results come back to this process, which writes them.

Output: every finished task is written at once as ``OUT.parts/part-NNNNNN.parquet`` beside
a ``manifest.json`` holding the study's hash; a rerun skips the parts already there (an
interrupted study resumes) and refuses a parts folder of another study. Then one tidy table,
a row per run sorted by (scene, point, start), goes to ``OUT`` (Parquet or CSV by suffix,
default ``STUDY.parquet``), the summary (outcome fractions per parameter point with 95 %
Wilson score intervals) to ``--summary`` (default ``OUT`` with ``.summary.json``) and its plot
to ``--png`` (default ``OUT`` with ``.png``; .png, .pdf or .svg by the suffix, at 300 dpi,
parameters and outcomes in words: :func:`plot_summary`). ``--json`` prints the summary document on
stdout; otherwise a table. A progress bar goes to stderr.

Needs the ``study`` extra (dask[distributed], pyarrow, matplotlib); without it the command
exits 2 naming the extra.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import os
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from app.cli.common import UsageError, output_path
from app.cli.plot_files import (
    PRINT_DPI,
    fit_legend,
    new_figure,
    plot_format,
    plot_path,
    require_matplotlib,
    save_figure,
    style,
)
from app.cli.plot_style import outcome_style
from app.cli.provenance import parquet_metadata, study_provenance
from app.cli.words import (
    outcome_label,
    parameter_label,
    parameter_symbol,
    parameter_value_text,
)
from qhcore import __version__
from qhcore import study as st

PART_GLOB = "part-*.parquet"
MANIFEST = "manifest.json"


def require_extra(serial: bool) -> None:
    """Raise a one-line :class:`UsageError` when a module of the ``study`` extra is missing."""
    needed = ["pyarrow", "matplotlib"] + ([] if serial else ["dask.distributed"])
    missing = []
    for name in needed:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise UsageError(f"sweep needs the 'study' extra (missing: {', '.join(missing)}): "
                         "pip install 'qh-sandbox[study]'")


# --- the table and its parts ------------------------------------------------------------


def table_schema(keys: Iterable[str]) -> Any:
    """The pyarrow schema of the table: the fixed columns and one float64 per parameter."""
    import pyarrow as pa

    fields = [pa.field("scene", pa.int64()), pa.field("point", pa.int64())]
    fields += [pa.field(k, pa.float64()) for k in keys]
    fields += [pa.field("start", pa.int64()), pa.field("seed", pa.int64()),
               pa.field("x", pa.float64()), pa.field("y", pa.float64()),
               pa.field("outcome", pa.string()), pa.field("stuck_kind", pa.string()),
               pa.field("goal_miss", pa.float64()), pa.field("time", pa.float64()),
               pa.field("min_clearance", pa.float64()),
               pa.field("final_x", pa.float64()), pa.field("final_y", pa.float64())]
    return pa.schema(fields)


class PartStore:
    """The folder of per-task Parquet parts and its manifest (the study's hash)."""

    def __init__(self, directory: Path, plan: st.Plan) -> None:
        self.directory = directory
        self.plan = plan
        self.schema = table_schema(plan.keys)
        manifest = directory / MANIFEST
        if directory.exists():
            if not directory.is_dir():
                raise UsageError(f"--out: {directory} exists and is not a folder")
            if manifest.exists():
                try:
                    old = json.loads(manifest.read_text(encoding="utf-8"))
                except (OSError, ValueError) as err:
                    raise UsageError(f"--out: {manifest}: unreadable manifest: {err}") from None
                if old.get("study_hash") != plan.hash:
                    raise UsageError(
                        f"--out: {directory} holds results of another study (hash "
                        f"{str(old.get('study_hash'))[:12]}, this one {plan.hash[:12]}): remove "
                        "it or choose another --out")
            elif any(directory.iterdir()):
                raise UsageError(f"--out: {directory} is not empty and has no {MANIFEST}: "
                                 "remove it or choose another --out")

    def open(self) -> None:
        """Create the folder and its manifest (once the tasks are about to run)."""
        manifest = self.directory / MANIFEST
        plan = self.plan
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            if not manifest.exists():
                _write_atomic(manifest, json.dumps({
                    "study_hash": plan.hash, "format": st.PLAN_FORMAT, "version": __version__,
                    "study": plan.study.name, "source": plan.source,
                    "tasks": len(plan.tasks), "keys": list(plan.keys)}, indent=2).encode())
        except OSError as err:
            raise UsageError(f"--out: {self.directory}: {err.strerror or err}") from None

    def path(self, task_id: int) -> Path:
        return self.directory / f"part-{task_id:06d}.parquet"

    def done(self) -> set[int]:
        if not self.directory.is_dir():
            return set()
        return {int(p.stem.split("-")[1]) for p in self.directory.glob(PART_GLOB)}

    def write(self, result: st.TaskResult) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pydict(result.columns, schema=self.schema)
        path = self.path(result.task_id)
        tmp = path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)

    def table(self) -> Any:
        """Every part, concatenated and sorted by (scene, point, start)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        ids = sorted(self.done())
        missing = sorted(set(range(len(self.plan.tasks))) - set(ids))
        if missing:
            raise UsageError(f"--out: {self.directory}: {len(missing)} parts missing")
        tables = [pq.read_table(self.path(i), schema=self.schema) for i in ids]
        table = pa.concat_tables(tables) if tables else self.schema.empty_table()
        return table.sort_by([("scene", "ascending"), ("point", "ascending"),
                              ("start", "ascending")])


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_table(table: Any, path: Path) -> None:
    """Parquet or CSV by suffix (written to a temporary name, then renamed)."""
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix.lower() == ".csv":
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, tmp)
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, tmp)
    os.replace(tmp, path)


# --- execution ---------------------------------------------------------------------------


def run_serial(tasks: Iterable[st.Task]) -> Iterator[st.TaskResult]:
    """Run tasks one by one in this process (the reference)."""
    for task in tasks:
        yield st.run_task(task)


def run_dask(tasks: list[st.Task], client: Any, plan_hash: str) -> Iterator[st.TaskResult]:
    """Submit every task to a Dask client; yield results as they finish."""
    from dask.distributed import as_completed

    if not tasks:
        return
    keys = [f"qh-sweep-{plan_hash[:16]}-{t.task_id}" for t in tasks]
    futures = client.map(st.run_task, tasks, key=keys, pure=False)
    for future, result in as_completed(futures, with_results=True):
        yield result
        future.release()


def local_cluster(workers: int) -> Any:
    """A LocalCluster on this machine: ``workers`` processes of one thread each, every
    socket on 127.0.0.1, no dashboard (the scheduler's bare HTTP routes, /health and the
    like, on a free loopback port rather than 8787)."""
    from dask.distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        host="127.0.0.1", dashboard_address=None,
                        worker_dashboard_address=None, silence_logs=logging.ERROR,
                        scheduler_kwargs={"dashboard": False,
                                          "dashboard_address": "127.0.0.1:0"})


class Progress:
    """A one-line progress bar on stderr (fraction of the estimated work done)."""

    def __init__(self, stream: TextIO | None, total: float, n_tasks: int) -> None:
        self.stream = stream
        self.total = max(total, 1e-12)
        self.n_tasks = n_tasks
        self.done = 0.0
        self.count = 0
        self.t0 = time.perf_counter()

    def update(self, cost: float) -> None:
        self.done += cost
        self.count += 1
        if self.stream is None:
            return
        frac = min(1.0, self.done / self.total)
        n = int(25 * frac)
        elapsed = time.perf_counter() - self.t0
        eta = elapsed * (1 - frac) / frac if frac > 0 else math.inf
        self.stream.write(f"\rsweep [{'#' * n}{'.' * (25 - n)}] {100 * frac:3.0f}% "
                          f"{self.count}/{self.n_tasks} chunks, {elapsed:.0f} s"
                          + (f", ~{eta:.0f} s left" if self.count < self.n_tasks else "")
                          + ("\n" if self.count >= self.n_tasks else ""))
        self.stream.flush()


# --- the command -------------------------------------------------------------------------


def _cores() -> int:
    """Cores this process may run on (the affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _paths(args: argparse.Namespace) -> tuple[Path, Path, Path]:
    out = Path(args.out) if args.out else Path(Path(args.study).stem + ".parquet")
    if out.suffix.lower() not in (".parquet", ".csv"):
        raise UsageError(f"--out: {out}: expected a .parquet or .csv file name")
    stem = out.with_suffix("")
    summary = Path(args.summary) if args.summary else stem.with_name(stem.name + ".summary.json")
    png = Path(args.png) if args.png else stem.with_name(stem.name + ".png")
    # checked before the study runs (a folder once got its plot silently as DIR.png)
    return output_path("--out", out), output_path("--summary", summary), \
        plot_path("--png", png)[0]


def run_sweep(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: must be at least 1, got {args.workers}")
    require_extra(args.serial)
    try:
        study, base_dir = st.resolve_study(args.study)
        plan = st.plan_study(study, source=str(args.study), base_dir=base_dir)
    except st.SceneError as err:
        raise UsageError(str(err)) from None
    out, summary_path, png_path = _paths(args)
    store = PartStore(out.with_name(out.name + ".parts"), plan)
    done = store.done()
    todo = [t for t in plan.tasks if t.task_id not in done]
    progress = Progress(None if args.no_progress else sys.stderr,
                        sum(t.cost for t in plan.tasks), len(plan.tasks))
    for t in plan.tasks:
        if t.task_id in done:
            progress.done += t.cost
            progress.count += 1
    t0 = time.perf_counter()
    robot_steps, task_seconds = 0, 0.0
    cluster = client = None
    if args.serial:
        execution, workers = "serial", 1
    elif args.scheduler:
        execution = "scheduler"
    else:
        execution = "local"
    try:
        if args.serial:
            results: Iterator[st.TaskResult] = run_serial(todo)
        else:
            from dask.distributed import Client

            if args.scheduler:
                try:
                    client = Client(args.scheduler, timeout=10)
                except (OSError, TimeoutError, ValueError) as err:
                    raise UsageError(f"--scheduler: cannot connect to {args.scheduler}: "
                                     f"{err}") from None
            elif todo:
                cluster = local_cluster(args.workers or _cores())
                client = Client(cluster)
            workers = len(client.scheduler_info()["workers"]) if client else 0
            results = run_dask(todo, client, plan.hash) if client else iter(())
        store.open()
        by_id = {t.task_id: t for t in todo}
        for result in results:
            store.write(result)
            robot_steps += result.robot_steps
            task_seconds += result.seconds
            progress.update(by_id[result.task_id].cost)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {len(store.done())} of {len(plan.tasks)} chunks are in "
              f"{store.directory}; run the same command again to resume", file=sys.stderr)
        return 130
    except ImportError as err:  # a worker of --scheduler without qh-sandbox, say
        raise UsageError(f"a worker could not import what the tasks need ({err}): install "
                         "qh-sandbox on every worker; the finished chunks stay in "
                         f"{store.directory}") from None
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - t0
    table = store.table()
    prov = study_provenance(args, plan.study.name, plan.source, plan.hash)
    try:
        write_table(table.replace_schema_metadata(parquet_metadata(prov)), out)
    except OSError as err:
        raise UsageError(f"--out: {out}: {err.strerror or err}") from None
    cols = table.to_pydict()
    summary = st.summarize(plan.keys, plan.points, cols["point"], cols["outcome"],
                           cols["stuck_kind"])
    doc: dict[str, Any] = {
        "study": plan.study.name, "source": plan.source, "hash": plan.hash,
        "parameters": {k: plan.study.parameters[k] for k in plan.keys},
        "n_scenes": len(plan.scenes), "n_points": len(plan.points), "n_runs": table.num_rows,
        "tasks": len(plan.tasks), "tasks_run": len(todo), "tasks_skipped": len(done),
        "execution": execution, "workers": workers, "wall_s": round(wall, 3),
        "robot_steps_run": robot_steps, "task_seconds_run": round(task_seconds, 3),
        "table": str(out), "summary": str(summary_path), "png": str(png_path),
        **summary, "provenance": prov,
    }
    try:
        plot_summary(png_path, doc)
        _write_atomic(summary_path, (json.dumps(doc, indent=1) + "\n").encode())
    except OSError as err:
        raise UsageError(f"--summary/--png: {err.strerror or err}") from None
    if args.json:
        print(json.dumps(doc))
    else:
        print(text_table(doc))
    return 0


def _fmt_value(v: float | None) -> str:
    return "none" if v is None else f"{v:g}"


def text_table(doc: dict[str, Any]) -> str:
    """The summary as an aligned text table: a row per parameter point."""
    keys = list(doc["parameters"])
    cats = doc["categories"]
    header = [*keys, "n", *cats]
    rows = []
    for g in doc["groups"]:
        row = [_fmt_value(g["parameters"][k]) for k in keys] + [str(g["n"])]
        for c in cats:
            f = g["fractions"][c]
            row.append("-" if f["fraction"] is None else
                       f"{f['fraction']:.3f} [{f['low']:.3f}, {f['high']:.3f}]")
        rows.append(row)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.append(f"{doc['n_runs']} runs in {doc['n_scenes']} scenes x {doc['n_points']} "
                 f"points; fractions with 95 % Wilson intervals; table {doc['table']}, "
                 f"summary {doc['summary']}, plot {doc['png']}")
    return "\n".join(lines)


def plot_summary(path: Path, doc: dict[str, Any], max_panels: int = 12,
                 dpi: float = PRINT_DPI) -> None:
    """Fraction of each outcome against the first parameter (bands: the Wilson interval),
    one panel per combination of the other parameters; bars without parameters. Written in
    the format of ``path``'s suffix at ``dpi``; parameters and outcomes in words with units
    (:mod:`app.cli.words`), each outcome its own colour, marker and dash pattern."""
    require_matplotlib("sweep")
    fmt = plot_format("--png", path)
    keys = list(doc["parameters"])
    groups = doc["groups"]
    cats = [c for c in doc["categories"]
            if any(g["counts"].get(c, 0) for g in groups)] or list(doc["categories"])
    with style():
        if not keys:
            fig = new_figure((5.0, 3.6), dpi)
            ax = fig.add_subplot()
            g = groups[0]
            fr = [g["fractions"][c] for c in cats]
            vals = [f["fraction"] or 0.0 for f in fr]
            err = [[v - (f["low"] or 0.0) for v, f in zip(vals, fr, strict=True)],
                   [(f["high"] or 0.0) - v for v, f in zip(vals, fr, strict=True)]]
            bars = ax.bar([outcome_label(c) for c in cats], vals, yerr=err, capsize=4,
                          color=[outcome_style(c).colour for c in cats], edgecolor="#1a1a1a",
                          lw=0.6)
            for bar, c in zip(bars, cats, strict=True):
                bar.set_hatch(outcome_style(c).hatch)
            ax.set_ylim(0, 1)
            ax.set_ylabel("fraction of runs (95 % Wilson interval)")
            ax.tick_params(axis="x", labelrotation=20)
            ax.set_title(f"{doc['study']} (n = {g['n']})")
            save_figure(fig, path, fmt, dpi, "--png")
            return
        xkey, others = keys[0], keys[1:]
        panels: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
        for g in groups:
            panels.setdefault(tuple(g["parameters"][k] for k in others), []).append(g)
        items = list(panels.items())[:max_panels]
        ncol = min(len(items), 3)
        nrow = math.ceil(len(items) / ncol)
        fig = new_figure((max(3.4 * ncol + 0.4, 4.6), 2.9 * nrow + 1.1), dpi)
        axes = fig.subplots(nrow, ncol, squeeze=False, sharey=True)
        xs_all = [g["parameters"][xkey] for g in groups]
        categorical = any(v is None for v in xs_all)
        labels = list(dict.fromkeys(_fmt_value(v) for v in xs_all))
        for ax, (combo, gs) in zip(axes.ravel(), items, strict=False):
            xv = np.array([labels.index(_fmt_value(g["parameters"][xkey])) if categorical
                           else g["parameters"][xkey] for g in gs], dtype=float)
            order = np.argsort(xv, kind="stable")
            xv = xv[order]
            gs = [gs[i] for i in order]
            for c in cats:
                f = [g["fractions"][c] for g in gs]
                y = np.array([np.nan if v["fraction"] is None else v["fraction"] for v in f])
                lo = np.array([np.nan if v["low"] is None else v["low"] for v in f])
                hi = np.array([np.nan if v["high"] is None else v["high"] for v in f])
                st = outcome_style(c)
                ax.plot(xv, y, color=st.colour, ls=st.dash, marker=st.marker, ms=4,
                        mec="#1a1a1a", mew=0.5, lw=1.4, label=outcome_label(c))
                ax.fill_between(xv, lo, hi, color=st.colour, alpha=0.18, lw=0)
            ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel(parameter_label(xkey))
            if categorical:
                ax.set_xticks(range(len(labels)),
                              [parameter_value_text(xkey, None) if t == "none" else t
                               for t in labels])
            n = sum(g["n"] for g in gs)
            title = ", ".join(f"{parameter_symbol(k)} = {parameter_value_text(k, v)}"
                              for k, v in zip(others, combo, strict=True))
            ax.set_title(f"{title} (n = {n})" if title else f"n = {n}", fontsize=8.5)
            ax.grid(alpha=0.3, lw=0.5)
        for ax in axes.ravel()[len(items):]:
            ax.set_visible(False)
        for row in axes:
            row[0].set_ylabel("fraction of runs\n(band: 95 % Wilson interval)")
        handles, names = axes[0, 0].get_legend_handles_labels()
        fit_legend(fig, handles, names, loc="outside lower center", frameon=False,
                   handlelength=3.0)
        fig.suptitle(doc["study"], fontsize=9.5)
        save_figure(fig, path, fmt, dpi, "--png")
