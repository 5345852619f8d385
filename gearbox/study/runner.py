"""Running a study: batches of samples on Dask (a local cluster or an existing one) or serially.

The process that runs the study (the client) draws the samples, skips those already on disk
(``resume``), splits the rest into batches and submits one task per batch. Each finished batch
comes back to the client, which writes its part file (so workers of a remote cluster need no
shared file system), updates the progress bar and logs the batch to the run's MCAP log.

Local cluster: one worker process per core (``processes=True``, one thread each), every
address on the loopback interface (scheduler, workers and dashboard on 127.0.0.1, ports chosen
by the operating system), numpy/BLAS pinned to one thread by the workers' environment and by
threadpoolctl inside each task. An existing cluster: ``scheduler="tcp://host:port"`` or the
``GEARBOX_DASK_SCHEDULER`` environment variable; its workers must have the same gearbox
installed.
"""
from __future__ import annotations

import logging
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core.errors import Problem, SpecError
from . import compute, store
from .sampling import sample_table
from .spec import Study

SCHEDULER_VARIABLE = "GEARBOX_DASK_SCHEDULER"
TOPIC_BATCHES = "/study/batches"
BATCH_FIELDS = ("batch", "samples", "ok", "failed", "done", "total", "wall_s", "rate_per_s")


class Progress:
    """Samples done, rate and ETA on one line of stderr."""

    def __init__(self, total: int, already: int, enabled: bool, stream=None):
        self.total, self.already, self.enabled = total, already, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.monotonic()
        self.done = already

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        dt = time.monotonic() - self.t0
        new = self.done - self.already
        rate = new / dt if dt > 0 else 0.0
        left = self.total - self.done
        eta = f"{left / rate:,.0f} s" if rate > 0 else "?"
        width = 30
        k = int(width * self.done / max(self.total, 1))
        self.stream.write(f"\rstudy [{'#' * k}{'.' * (width - k)}] {self.done}/{self.total} "
                          f"samples, {rate:.3g}/s, ETA {eta}   ")
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def batches_of(todo: np.ndarray, size: int) -> list:
    return [todo[i:i + size] for i in range(0, todo.size, size)]


MAX_BATCHES = 400


def default_batch_size(n: int, workers: int) -> int:
    """About four batches per worker (load balance against the last, slowest batch), at most
    64 samples a batch (bounded loss when a run is killed), but no more than
    :data:`MAX_BATCHES` batches: the client writes every part file (10-30 ms each here), which
    would otherwise become the bottleneck of a large cluster (benchmarks/bench_study.py)."""
    per_worker = math.ceil(n / (4 * max(workers, 1)))
    return max(1, min(64, per_worker), math.ceil(n / MAX_BATCHES))


def local_cluster(workers: int | None = None):
    """A LocalCluster of one single-threaded worker process per core, loopback only."""
    import dask
    from dask.distributed import LocalCluster
    n = workers or os.cpu_count() or 1
    env = {v: "1" for v in compute.THREAD_VARIABLES}
    # the workers' statistical profiler samples every thread's stack every 10 ms under the
    # GIL: it cost about 7 % of a worker's CPU time on configuration 1 speed maps, for a
    # dashboard view a study does not need
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            host="127.0.0.1", scheduler_port=0,
                            dashboard_address="127.0.0.1:0", protocol="tcp", env=env,
                            silence_logs=logging.ERROR)


def connect(scheduler: str | None, workers: int | None = None):
    """(client, cluster or None): an existing scheduler, or a new local cluster."""
    from dask.distributed import Client
    address = scheduler or os.environ.get(SCHEDULER_VARIABLE) or None
    if address:
        if not address.startswith(("tcp://", "tls://", "ws://", "wss://", "inproc://")):
            raise SpecError([Problem("--scheduler", "must be an address such as "
                                     "tcp://host:8786", address)])
        try:
            return Client(address, timeout="20s"), None
        except OSError as err:
            raise SpecError([Problem("--scheduler", f"cannot connect ({err})", address)]) \
                from None
    cluster = local_cluster(workers)
    return Client(cluster), cluster


def _dashboard(client) -> str | None:
    try:
        import bokeh  # noqa: F401  (the dashboard is served only with bokeh installed)
    except ImportError:
        return None
    return client.dashboard_link


def run_study(study: Study, out, *, scheduler: str | None = None, client=None,
              resume: bool = False, serial: bool = False, workers: int | None = None,
              batch_size: int | None = None, progress: bool = False, echo=None):
    """Run (or finish, with ``resume``) a study into folder ``out``; returns the results as a
    pandas DataFrame (one row per sample, in sample order).

    Parameters
    ----------
    study : Study
        From :func:`gearbox.study.spec.load_study`.
    out : path
        Output folder (:mod:`gearbox.study.store`).
    scheduler : str, optional
        Address of an existing Dask scheduler (default: ``$GEARBOX_DASK_SCHEDULER``, else a
        new local cluster of every core).
    client : dask.distributed.Client, optional
        Use this client (tests, notebooks) instead of connecting.
    serial : bool
        Compute the batches in this process, one after the other (no Dask).
    batch_size : int, optional
        Samples per task (default: the study's ``execution.batch_size``, else
        :func:`default_batch_size`).
    progress : bool
        Show the progress bar on stderr.
    echo : callable, optional
        Receives one-line messages for the user (the dashboard link, the summary).
    """
    from ..io.recorder import Recorder
    say = echo or (lambda msg: None)
    out = Path(out)
    table = sample_table(study)
    n = table.shape[0]
    store.prepare(out, study, n, resume)
    done = store.done_samples(out)
    todo = np.array(sorted(set(range(n)) - done), dtype=np.int64)
    run_no = len(list((out / store.LOGS).glob("run-*.mcap"))) + 1
    own = None
    if not serial and todo.size:
        if client is None:
            client, own = connect(scheduler, workers)
            own = (client, own)
        n_workers = max(1, len(client.nthreads()))
        link = _dashboard(client)
        if link:
            say(f"Dask dashboard: {link}")
    else:
        n_workers = 1
    size = batch_size or study.batch_size or default_batch_size(max(todo.size, 1), n_workers)
    batches = batches_of(todo, size)
    say(f"{study.name}: {n} samples, {len(done)} already done, {todo.size} to compute in "
        f"{len(batches)} batches of <= {size} on "
        + ("this process" if serial else f"{n_workers} Dask worker(s)"))
    meta = {"study": study.name, "study_sha256": study.sha256, "samples": n,
            "already_done": len(done), "to_compute": int(todo.size), "batches": len(batches),
            "batch_size": size, "workers": n_workers, "executor": "serial" if serial else "dask",
            "run": run_no}
    ctx = compute.context_of(study)
    bar = Progress(n, len(done), progress)
    t0 = time.monotonic()
    counts = {"ok": 0, "failed": 0}
    rec = Recorder(out / store.LOGS / f"run-{run_no:03d}.mcap", kind="study", metadata=meta,
                   description_toml=study.description_text,
                   attachments={"study.toml": ("application/toml", study.text.encode())})
    try:
        channel = rec.add_channel(TOPIC_BATCHES, BATCH_FIELDS)
        rec.log(0, f"study {study.name}: {todo.size} of {n} samples to compute")

        def finished(k: int, result: dict) -> None:
            store.write_part(out, study, result, f"part-r{run_no:03d}-b{k:06d}")
            ok = sum(s == "ok" for s in result["status"])
            counts["ok"] += ok
            counts["failed"] += len(result["status"]) - ok
            bar.update(len(result["sample"]))
            wall = time.monotonic() - t0
            new = bar.done - bar.already
            channel.write(int(wall * 1e9), [k, len(result["sample"]), ok,
                                            len(result["status"]) - ok, bar.done, n, wall,
                                            new / wall if wall > 0 else 0.0])

        if serial:
            for k, ids in enumerate(batches):
                finished(k, compute.run_batch(ctx, k, ids, table[ids]))
        elif batches:
            from dask.distributed import as_completed
            ctx_future = client.scatter(ctx, broadcast=True, hash=False)
            futures = {client.submit(compute.run_batch, ctx_future, k, ids, table[ids],
                                     pure=False, key=f"gearbox-study-{study.sha256[:12]}-"
                                     f"r{run_no}-b{k}"): k for k, ids in enumerate(batches)}
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
                fut.release()
        wall = time.monotonic() - t0
        result_file = store.finish(out, study)
        summary = {"samples_computed": int(todo.size), "ok": counts["ok"],
                   "failed": counts["failed"], "wall_s": round(wall, 3),
                   "results": str(result_file)}
        rec.log(max(1, int(wall * 1e9)), f"study {study.name} complete: {counts['ok']} ok, "
                f"{counts['failed']} failed, {wall:.3g} s")
        rec.finish("ok", summary)
    except BaseException as err:
        if not rec.finished:
            rec.finish("error", {"error": f"{type(err).__name__}: {err}"[:2000]})
        raise
    finally:
        if own is not None:
            own[0].close()
            if own[1] is not None:
                own[1].close()
    df = store.load(out)
    fails = df[df["status"] != "ok"]
    say(f"{study.name}: {len(df)} samples in {result_file} ({len(fails)} failed); "
        f"computed {todo.size} in {wall:.3g} s")
    return df
