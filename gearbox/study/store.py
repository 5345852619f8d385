"""Study results on disk: one Parquet part file per batch, and one file at the end.

Layout of an output folder::

    DIR/study.json            what the folder holds (study SHA-256, columns, sample count)
    DIR/parts/part-*.parquet  one per finished batch, written to a temporary name and renamed,
                              so a killed run leaves only whole part files
    DIR/results.parquet       all samples in sample order, written when the study completes
    DIR/logs/run-NNN.mcap     the MCAP log of each run (summary and per-batch progress)

Every Parquet file carries the study description, the transmission description and the
package versions in its schema metadata (keys ``gearbox.study``, ``gearbox.description``,
``gearbox.versions``, ``gearbox.study_sha256``). Why Parquet via pyarrow rather than
xarray/Zarr: a study's results are a table (one row per sample, scalar columns of mixed
types, including the failure reason as text), which is what Parquet stores natively; a folder
of part files is itself a readable dataset (``pyarrow.dataset``, pandas, polars, DuckDB,
Spark), appends need no locking or rewriting, and pyarrow is one wheel with no compiled
dependencies beyond numpy. Zarr suits n-dimensional arrays (whole speed maps per sample), which
the study does not keep.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from ..core.errors import Problem, SpecError

MANIFEST = "study.json"
PARTS = "parts"
RESULTS = "results.parquet"
LOGS = "logs"
FIXED = (("sample", "int64"), ("batch", "int64"), ("status", "string"), ("reason", "string"),
         ("compute_s", "float64"), ("cpu_s", "float64"))


def versions() -> dict:
    """Versions of the packages a result depends on."""
    from importlib import metadata

    from ..core.version import VERSION
    out = {"gearbox": VERSION, "python": sys.version.split()[0]}
    for name in ("numpy", "scipy", "dask", "distributed", "pyarrow", "pandas"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def schema(study):
    """The arrow schema of every part and of the result file, metadata included."""
    import pyarrow as pa
    types = {"int64": pa.int64(), "float64": pa.float64(), "string": pa.string()}
    fields = [pa.field(n, types[t]) for n, t in FIXED]
    fields += [pa.field(n, pa.float64()) for n in study.input_columns]
    fields += [pa.field(n, types[t]) for n, t in study.result_columns()]
    meta = {"gearbox.study": study.text, "gearbox.study_sha256": study.sha256,
            "gearbox.description": study.description_text,
            "gearbox.description_label": study.description_label,
            "gearbox.versions": json.dumps(versions())}
    return pa.schema(fields, metadata=meta)


def batch_table(study, batch: dict):
    """A batch result of :func:`gearbox.study.compute.run_batch` as an arrow table."""
    import pyarrow as pa
    sch = schema(study)
    cols = {n: batch[n] for n, _ in FIXED}
    for j, name in enumerate(study.input_columns):
        cols[name] = batch["values"][:, j]
    for name, _ in study.result_columns():
        cols[name] = batch[name]
    return pa.table({n: pa.array(cols[n], type=sch.field(n).type) for n in sch.names},
                    schema=sch)


def prepare(out: Path, study, n_samples: int, resume: bool) -> None:
    """Create the folder, or check that a resumed folder holds this very study."""
    man = out / MANIFEST
    if man.exists():
        try:
            held = json.loads(man.read_text())
        except (OSError, ValueError) as err:
            raise SpecError([Problem("--out", f"holds an unreadable {MANIFEST} ({err})",
                                     str(out))]) from None
        started = any((out / PARTS).glob("*.parquet"))
        if not resume and (started or held.get("sha256") != study.sha256):
            raise SpecError([Problem("--out", "already holds a study; use --resume to finish "
                                     "it, or choose another folder", str(out))])
        if held.get("sha256") != study.sha256:
            raise SpecError([Problem("--out", "holds a different study (its study or "
                                     "description file changed); --resume needs the same "
                                     "files", str(out))])
        return
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    (out / LOGS).mkdir(exist_ok=True)
    man.write_text(json.dumps({"format": "gearbox-study/1", "name": study.name,
                               "sha256": study.sha256, "samples": n_samples,
                               "inputs": list(study.input_columns),
                               "results": [n for n, _ in study.result_columns()],
                               "versions": versions()}, indent=1))


def done_samples(out: Path) -> set:
    """Sample numbers already in part files (temporary files of a killed run are removed)."""
    import pyarrow.parquet as pq
    done: set = set()
    for p in sorted((out / PARTS).glob("*")):
        if p.suffix != ".parquet":
            p.unlink()
            continue
        done.update(pq.read_table(p, columns=["sample"]).column(0).to_pylist())
    return done


def write_part(out: Path, study, batch: dict, name: str) -> Path:
    """Write one batch atomically (temporary file, fsync, rename)."""
    import pyarrow.parquet as pq
    final = out / PARTS / f"{name}.parquet"
    tmp = out / PARTS / f"{name}.tmp"
    pq.write_table(batch_table(study, batch), tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, final)
    return final


def read_parts(out: Path):
    """Every part file as one arrow table in sample order (the latest copy of a sample wins)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    files = sorted((out / PARTS).glob("*.parquet"))
    if not files:
        raise SpecError([Problem("results", "no part files (the study has not run)", str(out))])
    table = pa.concat_tables([pq.read_table(p) for p in files])
    samples = table.column("sample").to_numpy()
    order = np.argsort(samples, kind="stable")
    keep = np.ones(order.size, bool)
    keep[:-1] = samples[order][1:] != samples[order][:-1]
    return table.take(pa.array(order[keep]))


def finish(out: Path, study) -> Path:
    """Write ``results.parquet`` (all samples, sample order, with the study's metadata)."""
    import pyarrow.parquet as pq
    table = read_parts(out).replace_schema_metadata(schema(study).metadata)
    tmp = out / (RESULTS + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, out / RESULTS)
    return out / RESULTS


def load(out: str | Path):
    """Results of a study folder (complete or not) or of a results file as a pandas DataFrame;
    its ``attrs`` hold the study text, description text and versions."""
    import pyarrow.parquet as pq
    p = Path(out)
    if p.is_file():
        table = pq.read_table(p)
    elif (p / RESULTS).is_file():
        table = pq.read_table(p / RESULTS)
    elif (p / PARTS).is_dir():
        table = read_parts(p)
    else:
        raise SpecError([Problem("results", "not a study folder nor a results file", str(out))])
    df = table.to_pandas()
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    df.attrs.update({"study": meta.get("gearbox.study", ""),
                     "description": meta.get("gearbox.description", ""),
                     "versions": json.loads(meta.get("gearbox.versions", "{}")),
                     "study_sha256": meta.get("gearbox.study_sha256", "")})
    try:
        import tomllib
        text = tomllib.loads(df.attrs["study"])
        df.attrs["name"] = str(text.get("name", ""))
        df.attrs["inputs"] = [q["path"] for q in text.get("parameters", [])
                              if isinstance(q, dict) and q.get("path") in df.columns]
    except (ValueError, TypeError):
        pass
    return df
