"""Parameter study on a Dask LocalCluster against a serial loop, on this machine.

Prints, all measured in this run:
1. the speed-up of the local cluster (one single-threaded worker process per core, loopback)
   over the same study run serially in this process (same code, same part files written);
2. the scheduling overhead: per task for trivial Dask tasks, and per sample of the study
   (wall time x workers minus the samples' own compute time, divided by the samples);
3. a model of a 10,000-sample study over N workers: list scheduling of batches whose sample
   costs are drawn from the serial run's CPU times, plus the measured per-task overhead and
   the client's serial cost of writing each part file.

NOT the CLI defaults, on purpose: ``--samples`` (default 200) speed maps of configuration 1
with a Fourier excitation (examples/studies/config1_ste.toml) at reduced settings (40 speeds,
n_m = 2, n_s = 1, Floquet flags on), so that the serial baseline takes tens of seconds rather
than many minutes on a shared machine. The load average is printed: other users' jobs share
the two cores, so the speed-up is a lower bound of what an idle machine gives.

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 \\
        .venv/bin/python benchmarks/bench_study.py [--samples 200] [--workers 2]
"""
from __future__ import annotations

import argparse
import heapq
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
name = "bench"
description = "{base}"
[sampling]
method = "lhs"
samples = {n}
seed = 11
[[parameters]]
path = "meshes.mesh.excitation.ste.terms[0].amplitude"
distribution = "uniform"
low = 0.5e-6
high = 1.5e-6
[[parameters]]
path = "meshes.mesh.excitation.contact_length.terms[0].amplitude"
distribution = "uniform"
low = 0.0
high = 0.008
[compute]
mesh_harmonics = 2
shaft_harmonics = 1
[compute.speed_map]
from = 20.0
to = 1800.0
points = 40
dofs = ["pinion.y"]
stability = true
"""


def simulate(costs: np.ndarray, n_samples: int, workers: int, task_overhead: float,
             write_s: float, rng) -> tuple[float, int, int]:
    """(makespan [s], batch size, batches) of a study under list scheduling: batches of the
    default size go to the first free worker; each costs its samples plus one task overhead;
    the client writes part files one at a time as batches finish."""
    from gearbox.study.runner import default_batch_size
    size = default_batch_size(n_samples, workers)
    n_batches = math.ceil(n_samples / size)
    draw = rng.choice(costs, size=n_samples, replace=True)
    batch_cost = np.add.reduceat(draw, np.arange(0, n_samples, size)) + task_overhead
    free = [0.0] * workers
    ends = []
    for c in batch_cost:
        t = heapq.heappop(free) + c
        ends.append(t)
        heapq.heappush(free, t)
    client = 0.0
    for t in sorted(ends):
        client = max(client, t) + write_s
    return client, size, n_batches


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    from dask.distributed import Client

    from gearbox.study import api, store
    from gearbox.study.runner import local_cluster

    tmp = Path(tempfile.mkdtemp(prefix="bench_study_"))
    f = tmp / "study.toml"
    f.write_text(STUDY.format(base=ROOT / "examples" / "studies" / "config1_ste.toml",
                              n=args.samples))
    study = api.read(f)
    load0 = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load0[0]:.2f} {load0[1]:.2f} "
          f"{load0[2]:.2f} (1/5/15 min) at start")
    try:
        autogroup = Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        autogroup = False
    if autogroup:
        print("scheduler autogroups on: the kernel shares the cores fairly between sessions, "
              "so on a loaded\nmachine the processes of one session (serial loop or cluster) "
              "together get one session's share")
    print(f"study: {args.samples} LTV speed maps of config1_ste (40 speeds, n_m=2, n_s=1, "
          "Floquet flags), LHS over STE amplitude and contact-length variation")

    # warm this process and each worker with one sample (imports, first-call costs), so the
    # comparison is of computing a study, not of starting Python
    from gearbox.study.compute import context_of, run_batch
    from gearbox.study.sampling import sample_table
    ctx, first = context_of(study), sample_table(study)[:1]
    run_batch(ctx, 0, [0], first)
    t = time.perf_counter()
    serial = api.run(study, tmp / "serial", serial=True)
    t_serial = time.perf_counter() - t
    per_sample = serial["compute_s"].to_numpy()
    print(f"serial loop (this process):       {t_serial:8.2f} s  "
          f"({t_serial / args.samples * 1e3:.1f} ms per sample, of which compute "
          f"{per_sample.mean() * 1e3:.1f} ms)")

    t = time.perf_counter()
    cluster = local_cluster(args.workers)
    client = Client(cluster)
    t_start = time.perf_counter() - t
    # warm the workers (imports) so the comparison is of computing, not of starting Python
    client.run(run_batch, ctx, 0, [0], first)
    t = time.perf_counter()
    par = api.run(study, tmp / "dask", client=client)
    t_dask = time.perf_counter() - t
    n_batches = par["batch"].nunique()
    print(f"LocalCluster ({args.workers} workers):        {t_dask:8.2f} s  "
          f"({n_batches} batches; cluster start {t_start:.1f} s not included)")
    same = all(serial[c].equals(par[c]) for c in serial.columns
               if c not in ("compute_s", "cpu_s", "batch"))
    print(f"speed-up over the serial loop:    {t_serial / t_dask:8.2f} x   "
          f"(ideal {args.workers}; results identical: {same})")
    cpu_serial, cpu_dask = serial["cpu_s"].sum(), par["cpu_s"].sum()
    print(f"cores obtained (CPU time of the computing threads / wall): serial "
          f"{cpu_serial / t_serial:.2f}, cluster {cpu_dask / t_dask:.2f} of {os.cpu_count()}")
    print(f"CPU time per sample: serial {cpu_serial / args.samples * 1e3:.1f} ms, workers "
          f"{cpu_dask / args.samples * 1e3:.1f} ms")
    idle = cpu_serial / (cpu_dask / args.workers)
    print(f"speed-up from CPU times (the cores to ourselves, no other users): {idle:.2f} x")

    # overhead: trivial tasks, and the study's own non-compute time per sample
    n_trivial = 200
    t = time.perf_counter()
    futs = client.map(lambda i: i, range(n_trivial), pure=False)
    client.gather(futs)
    task_overhead = (time.perf_counter() - t) / n_trivial * args.workers
    dask_compute = par["compute_s"].to_numpy()
    overhead = (t_dask * args.workers - dask_compute.sum()) / args.samples
    print(f"scheduling overhead per trivial task (x workers): {task_overhead * 1e3:.2f} ms")
    print(f"study overhead per sample (wall x workers - compute, / samples): "
          f"{overhead * 1e3:.2f} ms  ({overhead / dask_compute.mean() * 100:.1f} % of a sample;"
          f" includes waiting for the last batch and the client's part-file writes)")
    t = time.perf_counter()
    for k in range(20):
        store.write_part(tmp / "dask", study, {**_batch_like(par, study), "sample":
                                               np.arange(8) + 10_000 + 8 * k}, f"bench-{k}")
    write_s = (time.perf_counter() - t) / 20
    print(f"client cost of writing one part file: {write_s * 1e3:.1f} ms")
    print(f"sample cost on the workers: mean {dask_compute.mean() * 1e3:.1f} ms wall, "
          f"{par['cpu_s'].mean() * 1e3:.1f} ms CPU; serial {per_sample.mean() * 1e3:.1f} ms "
          f"wall, {serial['cpu_s'].mean() * 1e3:.1f} ms CPU (wall/CPU above 1: cores shared "
          "with other users)")
    client.close()
    cluster.close()

    print("\nmodel: 10,000 samples costing the serial run's CPU times (a worker with a core to "
          "itself), default\nbatching, per-task overhead and part-file write as measured above "
          "(under load: pessimistic)")
    rng = np.random.default_rng(0)
    costs = serial["cpu_s"].to_numpy()
    base, *_ = simulate(costs, 10_000, 1, task_overhead, write_s, rng)
    print(f"{'workers':>8} {'batch':>6} {'batches':>8} {'makespan':>10} {'speed-up':>9} "
          f"{'efficiency':>10}")
    for n in (1, 2, 4, 8, 16, 32, 64, 128, 256, 512):
        t, size, nb = simulate(costs, 10_000, n, task_overhead, write_s, rng)
        print(f"{n:>8} {size:>6} {nb:>8} {t:>9.1f}s {base / t:>9.1f} {base / t / n:>10.2f}")
    load1 = os.getloadavg()
    print(f"\nload average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    shutil.rmtree(tmp, ignore_errors=True)


def _batch_like(df, study) -> dict:
    """A batch dict of 8 samples shaped like run_batch's output (to time the part write)."""
    rows = df.iloc[:8]
    out = {"batch": np.zeros(8, np.int64), "status": list(rows["status"]),
           "reason": list(rows["reason"]), "compute_s": rows["compute_s"].to_numpy(),
           "cpu_s": rows["cpu_s"].to_numpy(),
           "values": rows[list(study.input_columns)].to_numpy(float)}
    for name, _ in study.result_columns():
        out[name] = rows[name].to_numpy() if rows[name].dtype.kind == "f" else list(rows[name])
    return out


if __name__ == "__main__":
    main()
