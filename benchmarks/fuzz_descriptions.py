"""Fuzzing benchmark: mutated example descriptions and bad CLI arguments, counted.

Mutates every example description (tests/fuzz_mutations.py: type swaps, missing and unknown
fields, 0 / negative / NaN / inf / 1e308 / denormal values, duplicate names, gears on no or two
shafts, self-meshes and meshes on one shaft, loops that do not close, empty arrays, long and
Unicode names, bad excitation tables) and pushes each case through load -> validate -> build ->
modes, a sample through the CLI (check, modes --json) and a set of bad CLI arguments. Prints the
counts of every outcome: results, SpecErrors (exit 2), tracebacks, accepted nonsense (non-finite
or negative frequencies, asymmetric or non-finite matrices, bare NaN in JSON) and unbounded work
(a case slower than the bound), with the time per case against the plain example's time in the
same run. Writes benchmarks/results/fuzz_descriptions.txt.

    python benchmarks/fuzz_descriptions.py            # 10,000 + 300 CLI cases, seed 2026
    python benchmarks/fuzz_descriptions.py --cases 500 --cli 50 --seed 1
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import math
import random
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.fuzz_mutations import examples, mutate, timed_outcome, to_toml  # noqa: E402
from tests.test_fuzz import BAD_ARGS  # noqa: E402

SLOW_S = 10.0      # a case slower than this counts as unbounded work


def _cli(argv):
    from gearbox.cli.main import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
        except Exception as exc:  # noqa: BLE001 - a traceback is a finding
            return "traceback", f"{type(exc).__name__}: {exc}"[:160], ""
    return rc, out.getvalue(), err.getvalue()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--cli", type=int, default=300)
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    ex = examples()
    lines = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    # baseline: the unmutated examples, same pipeline, same run (after one warm-up pass)
    for _, d in ex:
        timed_outcome(d)
    t0 = time.perf_counter()
    for _, d in ex:
        kind, detail, _ = timed_outcome(d)
        assert kind == "ok", detail
    base = (time.perf_counter() - t0) / len(ex)
    counts, findings, per_example = collections.Counter(), collections.Counter(), \
        collections.Counter()
    slowest = 0.0
    t0 = time.perf_counter()
    for _ in range(args.cases):
        name, d = rng.choice(ex)
        kind, detail, dt = timed_outcome(mutate(d, rng))
        slowest = max(slowest, dt)
        if dt > SLOW_S:
            kind, detail = "unbounded", f"{dt:.1f} s"
        counts[kind] += 1
        per_example[name] += 1
        if kind not in ("ok", "spec_error"):
            findings[(kind, name, detail[:100])] += 1
    wall = time.perf_counter() - t0
    say(f"descriptions: {args.cases} mutated cases of {len(ex)} examples "
        f"({', '.join(f'{k} {v}' for k, v in sorted(per_example.items()))}), seed {args.seed}")
    say(f"  results (finite, non-negative frequencies, symmetric assembly): {counts['ok']}")
    say(f"  SpecError with path, rule, value: {counts['spec_error']}")
    say(f"  tracebacks: {counts['traceback']}   accepted nonsense: {counts['nonsense']}   "
        f"SpecError without path/rule: {counts['bad_error']}   unbounded work (> {SLOW_S:g} s): "
        f"{counts['unbounded']}")
    say(f"  time per case {wall / args.cases * 1e3:.1f} ms = {wall / args.cases / base:.2f} x "
        f"the plain examples' {base * 1e3:.1f} ms; slowest case {slowest:.2f} s")
    for (kind, name, detail), n in findings.most_common(20):
        say(f"    {n} x {kind} [{name}] {detail}")

    # a sample through the CLI
    cli = collections.Counter()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.cli):
            name, d = rng.choice(ex)
            path = Path(tmp, f"case{k}.toml")
            path.write_text(to_toml(mutate(d, rng)), encoding="utf-8")
            for cmd in (["check", str(path)], ["modes", str(path), "--json"]):
                rc, out, err = _cli(cmd)
                if rc == "traceback" or "Traceback" in err:
                    cli["traceback"] += 1
                elif rc not in (0, 2):
                    cli[f"exit {rc}"] += 1
                elif rc == 2:
                    cli["exit 2"] += 1
                elif cmd[0] == "modes":
                    try:
                        f = json.loads(out, parse_constant=lambda c: (_ for _ in ()).throw(
                            ValueError(c)))["frequencies_hz"]
                        ok = all(math.isfinite(x) and x >= 0 for x in f)
                    except ValueError:
                        ok = False
                    cli["exit 0" if ok else "nonsense"] += 1
                else:
                    cli["exit 0"] += 1
        say(f"CLI: {args.cli} mutated descriptions x (check, modes --json): "
            + ", ".join(f"{k} {v}" for k, v in sorted(cli.items())))
        # bad arguments of every command, in an empty folder: exit 2 and nothing written
        bad = collections.Counter()
        with contextlib.chdir(tmp):
            work = Path(tmp, "args")
            work.mkdir()
            with contextlib.chdir(work):
                for argv in BAD_ARGS:
                    t1 = time.perf_counter()
                    rc, out, err = _cli(argv)
                    dt = time.perf_counter() - t1
                    wrote = bool(list(work.iterdir()))
                    if rc == "traceback" or "Traceback" in err:
                        bad["traceback"] += 1
                    elif rc == 2 and not wrote:
                        bad["exit 2 before work"] += 1
                    elif rc == 0 and argv[:2] == ["response", "config2"]:
                        bad["valid (default --dof)"] += 1
                    else:
                        bad[f"exit {rc}{' after writing' if wrote else ''}"] += 1
                    if dt > SLOW_S:
                        bad["unbounded"] += 1
        say(f"CLI arguments: {len(BAD_ARGS)} bad argument sets: "
            + ", ".join(f"{k} {v}" for k, v in sorted(bad.items())))
    out = ROOT / "benchmarks" / "results" / "fuzz_descriptions.txt"
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"written {out}")
    return 0 if not (counts["traceback"] or counts["nonsense"] or counts["unbounded"]
                     or cli["traceback"] or cli["nonsense"] or bad["traceback"]) else 1


if __name__ == "__main__":
    sys.exit(main())
