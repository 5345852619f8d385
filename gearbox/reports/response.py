"""The forced-response part of the main job: the paper's §5-6 on configuration 1.

- Figs. 10-13: the response at 30 Hz by harmonic balance with the paper's two harmonic sets
  (n_s = 2, n_m = 2 and n_s = 4, n_m = 3) against a time integration over the whole period.
- Figs. 16-17: LTI and LTV speed maps of the pinion's line-of-action translation for the four
  excitation cases of Table 5, with parametrically unstable speeds flagged.
- Table 6: r.m.s. at 8.14, 53.5 and 660 Hz, ours next to the paper's (amplitudes are not
  comparable: the paper's excitation amplitudes are unpublished; see docs/model.md §6).

Every computation is logged to MCAP (:mod:`gearbox.io.runlog`); plots go next to the logs.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.description_file import embedded_text, parse_text
from ..model.settings import CASES, ModelSettings, build
from ..solve import harmonic_balance as hb
from ..solve.harmonic_sets import paper_harmonic_set
from ..solve.speed_map import speed_map

DOF = "pinion.y"
# Table 6 of the paper, Y1 r.m.s. as printed (its unit label is garbled in the source text)
TABLE_6 = {8.14: {"LTV": (0.0, 2.745, 0.379, 66.773), "LTI": (0.0, 1.987, 0.0, 1.987)},
           53.5: {"LTV": (1.833, 1.646, 2.976, 22.43), "LTI": (1.624, 1.559, 1.624, 1.559)},
           660.0: {"LTV": (0.0, 6.499, 0.379, 88.59), "LTI": (0.0, 5.032, 0.0, 5.032)}}


def response_at_30hz(out: Path, text: str, quick: bool) -> dict:
    """Figs. 10-13: HB with (2, 2) and (4, 3) against time integration over one period."""
    from ..io.runlog import log_steady_state
    from ..plot.results import plot_response
    from ..transient.methods import create_stepper
    from ..transient.step_io import StepInputs

    tx = parse_text(text)
    settings = ModelSettings(case="II", damping=1e-4)
    system = build(tx, settings)
    written, lines = {}, []
    ref = hb.solve(system, 30.0, paper_harmonic_set(tx, 6, 6, system=system))
    _, q0 = ref.time_history(np.array([0.0]))
    _, v0 = ref.time_history(np.array([0.0]), derivative=1)
    # samples over the period: well above twice the highest harmonic (no aliasing)
    n = max(2000 if quick else 8000, 4 * int(ref.harmonics.max()))
    times = np.arange(1, n + 1) * ref.period / n
    stepper = create_stepper(system, "fast", q0=q0[:, 0], qdot0=v0[:, 0])
    i = system.dof_index(DOF)
    x = [q0[i, 0]]
    for t in times[:-1]:
        stepper.advance(t, StepInputs(30.0))
        x.append(stepper.q[i])
    t_int = np.concatenate([[0.0], times[:-1]])
    x = np.array(x)
    for n_m, n_s in ((2, 2), (3, 4)):
        st = hb.solve(system, 30.0, paper_harmonic_set(tx, n_m, n_s, system=system))
        _, q = st.time_history(t_int)
        gap = np.sqrt(np.mean((q[i] - x) ** 2)) / st.rms(DOF)
        tag = f"hb_ns{n_s}_nm{n_m}"
        written[f"{tag}_png"] = out / f"response_30hz_{tag}.png"
        plot_response(
            st, DOF, written[f"{tag}_png"], verify=(t_int, x),
            title=f"config1 case II, {DOF} at 30 Hz: HB n_s={n_s}, n_m={n_m} vs time integration")
        log_steady_state(out / f"response_30hz_{tag}.mcap", st, description_text=text,
                         model_settings=settings, description_label="embedded:config1")
        written[f"{tag}_log"] = out / f"response_30hz_{tag}.mcap"
        lines.append(f"30 Hz, n_s = {n_s}, n_m = {n_m}: {len(st.harmonics)} orders, r.m.s. gap "
                     f"to time integration {gap:.2e} (error estimate {st.error_estimate:.1e})")
    return written, lines


def speed_maps(out: Path, text: str, quick: bool) -> tuple[dict, list, dict]:
    """Figs. 16-17 for cases I-IV and the Table 6 values from the same maps."""
    from ..io.runlog import log_speed_map
    from ..plot.results import plot_speed_maps

    tx = parse_text(text)
    written, lines, table = {}, [], {}
    check = np.array(sorted(TABLE_6))
    for case in CASES:
        n = 300 if quick else 2000
        speeds = np.unique(np.concatenate([np.geomspace(1.0, 1800.0, n), check]))
        results = {}
        for model in ("LTI", "LTV"):
            s = ModelSettings(model=model, case=case)
            r = speed_map(tx, s, speeds, DOF, shaft_harmonics=2)
            results[model] = r
            path = out / f"speed_map_case{case}_{model}.mcap"
            log_speed_map(path, r, description_text=text, model_settings=s,
                          description_label="embedded:config1")
            written[f"case{case}_{model}_log"] = path
            table[(case, model)] = [r.rms_of(DOF)[np.argmin(abs(speeds - c))] for c in check]
        written[f"case{case}_png"] = out / f"speed_map_case{case}.png"
        plot_speed_maps(
            results, written[f"case{case}_png"],
            f"config1, case {case}: r.m.s. of {DOF} (paper Figs. 16-17)")
        ranges = results["LTV"].unstable_ranges()
        lines.append(f"case {case}: {speeds.size} speeds; parametrically unstable (LTV, Floquet): "
                     + (", ".join(f"{a:.4g}-{b:.4g} Hz" for a, b in ranges) if ranges else "none"))
    return written, lines, table


def table6_text(table: dict) -> str:
    rows = [f"{'speed [Hz]':>10} {'model':>5} | " + " ".join(f"{'ours ' + c:>11}" for c in CASES)
            + " | " + " ".join(f"{'paper ' + c:>9}" for c in CASES)]
    for k, c in enumerate(sorted(TABLE_6)):
        for model in ("LTV", "LTI"):
            ours = " ".join(f"{table[(case, model)][k] * 1e6:>9.4f}um" for case in CASES)
            paper = " ".join(f"{v:>9.3f}" for v in TABLE_6[c][model])
            rows.append(f"{c:>10g} {model:>5} | {ours} | {paper}")
    rows.append("Only the pattern (which entries vanish, where LTV exceeds LTI) is comparable: "
                "the paper's excitation amplitudes are unpublished.")
    return "\n".join(rows)


def run(out: Path, quick: bool = False) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    text = embedded_text("config1")
    written, lines = response_at_30hz(out, text, quick)
    w2, l2, table = speed_maps(out, text, quick)
    written.update(w2)
    report = "\n".join(lines + l2) + "\n\nTable 6 (Y1 r.m.s.):\n" + table6_text(table)
    (out / "forced_response.txt").write_text(report + "\n")
    written["report"] = out / "forced_response.txt"
    print(report)
    print("\nwritten:\n" + "\n".join(f"  {k}: {v}" for k, v in written.items()))
    return written
