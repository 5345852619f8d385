"""Fuzzing the log readers: corrupted and crafted logs through every log command.

Writes good logs of every kind (tests/log_cases.py), then >= 1,000 corrupted ones (a bit flip
in every kind of record and field group, the high byte of every record length, zeroed
ranges, truncations, zero-filled 8 GiB sparse tails; also the logs of the previous format
in tests/data) and crafted ones (well-formed, hostile or broken contents: description
``file`` paths such as /etc/passwd, /proc/self/environ, /dev/zero; settings out of range,
NaN or of the wrong type; bad stepper-state JSON; shortened topics). Each case runs
``gearbox log info``, ``gearbox replay`` and ``gearbox log recover`` (then ``replay`` of
what was recovered) through ``gearbox.cli.main`` in a forked child with a timeout, and counts:

- tracebacks: an exception escaping the CLI (or "Traceback" in its output);
- hangs: a case that does not finish within the timeout;
- silent wrong answers: a damaged or crafted log that ``replay`` accepts (exit 0) or that
  ``log info`` reports as verified without a problem;
- leaks: output quoting /etc/passwd, the environment or a secret placed in it;
- recoveries without a stated repair: ``log recover`` of a damaged finished log that says
  nothing about the damage and whose result replays.
Logs of format gearbox-mcap/1 have no data-section CRC: their metadata bytes cannot be
verified, so their silent answers are counted apart.

Run: .venv/bin/python benchmarks/fuzz_logs.py [--cases N] [--timeout S]
(writes benchmarks/results/fuzz_logs.txt)
"""
import argparse
import contextlib
import io
import multiprocessing
import os
import sys
import tempfile
import time
import traceback
from collections import Counter

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import log_cases  # noqa: E402
import numpy as np  # noqa: E402

from gearbox.cli import main as cli  # noqa: E402

SECRET_VAR = "GEARBOX_FUZZ_SECRET"


def _commands(path, work):
    out = {}
    dst = os.path.join(work, "recovered.mcap")
    for name, argv in (("info", ["log", "info", path]), ("replay", ["replay", path]),
                       ("recover", ["log", "recover", path, dst]),
                       ("replay_recovered", ["replay", dst])):
        if name == "replay_recovered" and out["recover"][0] != 0:
            break
        o, e = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
                rc = cli.main(argv)
        except SystemExit as exc:
            rc = exc.code
        except BaseException:                     # noqa: BLE001 - what the fuzz counts
            rc = "traceback"
            e.write(traceback.format_exc())
        out[name] = (rc, o.getvalue()[-4000:], e.getvalue()[-4000:])
    with contextlib.suppress(OSError):
        os.unlink(dst)
    return out


def _child(conn, path, work):
    try:
        conn.send(_commands(path, work))
    except BaseException:                         # noqa: BLE001
        conn.send({"child": ("traceback", "", traceback.format_exc())})


def run_case(path, work, timeout):
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(child, path, work))
    t0 = time.monotonic()
    p.start()
    child.close()
    result = None
    if parent.poll(timeout):
        try:
            result = parent.recv()
        except EOFError:
            result = {"child": ("died", "", "")}
    p.join(5)
    if p.is_alive():
        p.kill()
        p.join()
    parent.close()
    return result, time.monotonic() - t0


def _leak_markers():
    marks = [os.environ.get(SECRET_VAR, log_cases.SECRET)]
    try:
        first = open("/etc/passwd").readline().strip()
        if first:
            marks.append(first)
    except OSError:
        pass
    if len(os.environ.get("PATH", "")) >= 12:
        marks.append(os.environ["PATH"])
    return marks


def classify(kind, result, marks):
    """Findings of one case: a set of 'traceback', 'hang', 'silent', 'leak', 'unstated'."""
    if result is None:
        return {"hang"}
    found = set()
    texts = []
    for rc, out, err in result.values():
        texts += [out, err]
        if rc in ("traceback", "died") or "Traceback" in err or rc not in (0, 1, 2):
            found.add("traceback")
    if any(m in t for m in marks for t in texts):
        found.add("leak")
    replay = result.get("replay")
    info = result.get("info")
    if replay and replay[0] == 0:
        found.add("silent")
    if kind != "crafted" and info and info[0] == 0 and "verified:" in info[1] \
            and "PROBLEM" not in info[1]:       # (a crafted log is well-formed: it verifies)
        found.add("silent")
    rec = result.get("recover")
    if kind == "corrupted" and rec and rec[0] == 0 and "repair:" not in rec[1] \
            and "scan stopped: end of data section" in rec[1] and "FAILS" not in rec[1] \
            and result.get("replay_recovered", (1,))[0] == 0:
        found.add("unstated")
    return found


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000,
                        help="least number of corrupted + crafted cases (default 1000)")
    parser.add_argument("--timeout", type=float, default=60.0, help="per case [s]")
    parser.add_argument("--seed", type=int, default=12)
    parser.add_argument("--out", default=os.path.join(HERE, "results", "fuzz_logs.txt"))
    args = parser.parse_args()
    if SECRET_VAR not in os.environ:              # in the environment /proc/self/environ shows
        os.execve(sys.executable, [sys.executable] + sys.argv,
                  {**os.environ, SECRET_VAR: log_cases.SECRET})
    rng = np.random.default_rng(args.seed)
    marks = _leak_markers()
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="gearbox-fuzz-") as tmp:
        bases = log_cases.write_bases(os.path.join(tmp, "bases"))
        v1 = {f"v1_{k}": os.path.join(HERE, "..", "tests", "data", f"v1_{k}.mcap")
              for k in ("transient", "steady_state", "speed_map")}
        cases = []                                # (kind, label, path)
        for label, path in log_cases.crafted(bases, os.path.join(tmp, "crafted")):
            cases.append(("crafted", label, path))
        for i, (name, src) in enumerate(list(bases.items()) + list(v1.items())):
            for keep, label in ((1.0, "finished + 8 GiB zero tail"),
                                (0.5, "half + 8 GiB zero tail")):
                path = os.path.join(tmp, f"tail_{name}_{keep}.mcap")
                log_cases.zero_tail(src, path, keep)
                cases.append(("tail", f"{name}: {label}", path))
        pool = []
        for name, src in list(bases.items()) + list(v1.items()):
            data = open(src, "rb").read()
            for label, bad in log_cases.corruptions(data, rng, flips_per_region=6, zeroed=30,
                                                    truncations=30):
                kind = "truncated" if label == "truncated" else \
                    "v1" if name.startswith("v1") else "corrupted"
                pool.append((kind, f"{name}: {label}", bad))
        need = max(0, args.cases - len(cases))
        extra = max(0, need - len(pool))
        while extra > 0:                          # more flips, spread like the first ones
            name, src = list(bases.items())[extra % len(bases)]
            data = open(src, "rb").read()
            for label, bad in log_cases.corruptions(data, rng, 1, 0, 0)[:extra]:
                pool.append(("corrupted", f"{name}: {label}", bad))
                extra -= 1
        files = os.path.join(tmp, "cases")
        os.makedirs(files)
        for i, (kind, label, bad) in enumerate(pool):
            path = os.path.join(files, f"case_{i:05d}.mcap")
            with open(path, "wb") as f:
                f.write(bad)
            cases.append((kind, label, path))
        work = os.path.join(tmp, "work")
        os.makedirs(work)
        counts, findings, times = Counter(), [], []
        per_kind = Counter()
        for kind, label, path in cases:
            result, dt = run_case(path, work, args.timeout)
            times.append(dt)
            per_kind[kind] += 1
            for f in classify(kind, result, marks):
                key = f"{f} (format /1)" if kind == "v1" and f == "silent" else f
                counts[key] += 1
                findings.append((key, kind, label, result))
            if kind != "truncated" and kind != "tail":
                os.unlink(path) if path.startswith(files) else None
    wall = time.monotonic() - t_start
    lines = [f"gearbox log fuzzing: {len(cases)} cases "
             f"({', '.join(f'{n} {k}' for k, n in sorted(per_kind.items()))}), "
             f"seed {args.seed}, timeout {args.timeout:g} s per case, {wall:.0f} s in all "
             f"(slowest case {max(times):.2f} s, median {np.median(times):.3f} s)",
             "commands per case: log info, replay, log recover (+ replay of the recovered file)"]
    for key in ("traceback", "hang", "silent", "leak", "unstated", "silent (format /1)"):
        lines.append(f"  {key:22s} {counts.get(key, 0)}")
    by_label = Counter(label.split(": ", 1)[-1].split(" (")[0] for _, kind, label, _ in
                       [(0, k, l, 0) for k, l, _ in cases])
    lines.append(f"  distinct mutation kinds: {len(by_label)}")
    for key, kind, label, result in findings[:40]:
        lines.append(f"  - {key}: [{kind}] {label}")
        if result:
            for name, (rc, out, err) in result.items():
                tail = (err or out).strip().splitlines()[-1:] if (err or out).strip() else []
                lines.append(f"      {name}: rc {rc} {tail[0][:160] if tail else ''}")
    text = "\n".join(lines)
    print(text)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        f.write(text + "\n")


if __name__ == "__main__":
    main()
