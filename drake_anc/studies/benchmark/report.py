"""The benchmark's report: markdown tables from ``measure.run_benchmark``'s
results, and the files (``results.md``, ``results.json``), written as one
change and never over an earlier benchmark's without ``force``."""

from __future__ import annotations

import json
from pathlib import Path

from ...outputs.files import (OutputError, atomic_write_many, check_file_destination,
                              check_report_destination, make_report_folder)

#: The files a benchmark writes into its folder.
RESULT_FILES = ("results.md", "results.json")


def _search(b):
    return ", ".join(f"{e['step_s'] * 1e3:g} ms: {e['e1_max_difference_relative']:.1e}" if e["diverged"] is None
                     else f"{e['step_s'] * 1e3:g} ms: diverged" for e in b["step_search"])


def headline_rows(results: dict) -> list:
    c = results["continuous"]
    d, b, f = c["diagram"], c["baseline"], c["floor"]
    integ = d["integrator"]
    rows = [
        "| figure | this run | baseline in the same run | ratio |",
        "|---|---|---|---|",
        f"| continuous Section V, real-time factor ({c['sim_seconds']:g} s simulated; {integ['scheme']}, accuracy "
        f"{integ['accuracy']:g}, max step {integ['max_step_size'] * 1e3:g} ms) | **{d['realtime_factor']:.2f}** "
        f"| plain RK4 loop, no Diagram, h = {b['step_s'] * 1e3:g} ms: {b['realtime_factor']:.2f} "
        f"| {c['ratio_diagram_to_baseline']:.2f} (wall, diagram / loop) |",
        f"| continuous Section V, wall us per derivative evaluation ({d['derivative_evaluations_per_sim_s']:.0f} "
        f"evaluations per simulated s) | {d['us_per_derivative_evaluation']:.0f} "
        f"| floor: the same plant and integrator, C++ sources only, {f['fixed_steps']} fixed steps: "
        f"{f['us_per_derivative_evaluation']:.1f} | **{f['ratio_diagram_to_floor']:.2f}x the floor** |",
        f"| plain loop's match to the diagram (max e1 difference / peak; tolerance {b['tolerance_e1_relative']:g}) "
        f"| | {b['step_search'][-1].get('e1_max_difference_relative', float('nan')):.2e} "
        f"({'matched' if b['matched_within_tolerance'] else 'NOT matched at the finest step'}; tried {_search(b)}) | |",
    ]
    for r in results["sampled_controller"]["rows"]:
        rows.append(
            f"| fixed-rate controller, {r['case']}: real-time factor (h lambda_max {r['h_lambda']:.2f}, robust slope "
            f"{r['robust_slope_Nm_s_per_rad']:.0f} N m s/rad, eps1 {r['effective_epsilon']:.3g}) "
            f"| **{r['realtime_factor']:.2f}** | continuous: {1.0 / d['wall_s_per_sim_s']:.2f} "
            f"| {1.0 / r['ratio_to_continuous']:.2f} (speed-up) |")
        rows.append(
            f"| ... its accuracy: position error RMS over the run, max difference to continuous, wrist torque "
            f"ripple (std, second half) | {r['position_error_rms_m'] * 1e3:.3f} mm; "
            f"{r['max_position_error_difference_m'] * 1e3:.3f} mm; {r['wrist_torque_ripple_Nm']:.3g} N m "
            f"| continuous: {r['continuous_position_error_rms_m'] * 1e3:.3f} mm | |")
    lat = results["controller_update_latency"]
    rows.append(
        f"| fixed-rate controller update (torque + both law updates through Drake contexts), median / p99 "
        f"| {lat['drake']['median_us']:.0f} / {lat['drake']['p99_us']:.0f} us "
        f"| the same compiled functions called directly: {lat['plain']['median_us']:.0f} / "
        f"{lat['plain']['p99_us']:.0f} us | {lat['ratio_median']:.2f} |")
    nodes = results["node_count"]
    for r in nodes["rows"]:
        rows.append(f"| one derivative evaluation of the diagram, l = {r['l']} nodes | {r['us']:.0f} us "
                    f"| l = {nodes['reference_l']} | {r['ratio_to_l64']:.2f} |")
    older = results.get("older_checkout")
    if older and "rows" in older:
        for r in older["rows"]:
            rows.append(f"| {r['case']}, real-time factor: this checkout against `{older['checkout']}` "
                        f"(alternated, {older.get('interleaved_repeats', 1)} runs each) "
                        f"| {r['realtime_factor']:.2f} | {r['older_realtime_factor']:.2f} | "
                        f"**{r['speedup']:.2f}x faster** |")
    elif older:
        rows.append(f"| the older checkout `{older['checkout']}` | failed: {older['failed']} | | |")
    return rows


def _g(x, digits=3) -> str:
    """``x`` to ``digits`` figures, whole numbers from 1000 up (with thousands separators)."""
    return f"{x:,.0f}" if abs(x) >= 1000 else f"{x:.{digits}g}"


def _gains(r) -> str:
    return f"`[{', '.join(f'{k:.2g}' for k in r['K1'])}]`; {r['robust_epsilon']:.2g}"


def _error(r) -> str:
    e = r["position_error_after_5s_m"]
    if e is None:
        return "the run ends before 5 s"
    text = f"{e['rms'] * 1e3:.2f} / {e['peak'] * 1e3:.2f} mm"
    return text + (f" ({r['error_ratio_to_shipped_ur5']:.2f})" if r.get("error_ratio_to_shipped_ur5") else "")


def arm_rows(results: dict) -> list:
    """The other arms' table (``measure.bench_arms``), Section V's row first."""
    arms = results["arms"]
    if not arms["rows"]:
        return []
    rows = [
        f"| arm ({arms['sim_seconds']:g} s runs) | joints | `K1`; `eps1` | `lambda_max` along the run, 1/s "
        f"(x Section V's budget {_g(arms['budget_per_s'])}; the design path's; the damping's alone) "
        f"| integrator steps per simulated s (x Section V's) | wall s per simulated s (x Section V's) "
        f"| position error RMS / peak after 5 s (RMS x the shipped UR5's) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in arms["rows"]:
        if "failed" in r:
            rows.append(f"| {r['arm']} | | | | | | {r['failed'][:400].replace('|', '/')} |")
            continue
        rows.append(
            f"| {r['arm']} | {r['joints']} | {_gains(r)} | {_g(r['lambda_max_run'])} "
            f"({r['lambda_ratio_to_budget']:.2f}; {r['lambda_design_ratio_to_budget']:.2f}; "
            f"{r['lambda_max_damping_alone'] / arms['budget_per_s']:.2g}) "
            f"| {_g(r['steps_per_sim_s'])} ({r['steps_ratio_to_section_v']:.2f}) "
            f"| {r['wall_s_per_sim_s']:.3f} ({r['wall_ratio_to_section_v']:.2f}) | {_error(r)} |")
    return rows


def profile_rows(results: dict) -> list:
    prof = results["profile"]
    cont, samp = prof["continuous"], prof["sampled_2kHz"]
    names = list(cont["systems"]) + [n for n in samp["systems"] if n not in cont["systems"]]

    def cell(p, name, per_evaluation=True):
        f = p["systems"].get(name) if name in p["systems"] else p.get(name)
        if f is None:
            return "—"
        text = f"{f['ms_per_simulated_s']:.0f}"
        return text + (f" ({f['us_per_evaluation']:.1f} us per evaluation)" if per_evaluation else "")

    return [
        "| system (exclusive wall time of its Python callbacks) | continuous, ms per simulated s | "
        "2 kHz fixed rate, ms per simulated s |",
        "|---|---|---|",
        *[f"| {name} | {cell(cont, name)} | {cell(samp, name, False)} |" for name in names],
        f"| all Python callbacks | {cell(cont, 'python')} | {cell(samp, 'python', False)} |",
        f"| the rest: integrator, plant, framework | {cell(cont, 'other')} | {cell(samp, 'other', False)} |",
        f"| total (one profiled run; timing adds ~1 us per callback) | {cell(cont, 'total')} "
        f"| {cell(samp, 'total', False)} |",
    ]


def integrator_rows(results: dict) -> list:
    integ = results["integrators"]
    default = integ["rows"][0]
    return [
        f"| simulator (continuous Section V) | derivative evaluations per simulated s "
        f"| max e1 error against `{integ['reference']}`, relative to its peak |",
        "|---|---|---|",
        *[(f"| `{r['simulator']}`{' (the default)' if r is default else ''} | "
           + (f"failed: {r['failed']} | |" if "failed" in r else
              f"{r['derivative_evaluations_per_sim_s']:.0f} | {r['e1_max_error_relative']:.1e} |"))
          for r in integ["rows"]],
    ]


def markdown(results: dict) -> str:
    m = results["machine"]
    load = results["load_average_1_5_15min"]
    arms = arm_rows(results)
    arms_block = ["Other arms, continuous, against Section V run as long in the same run "
                  "(`drake_anc/studies/benchmark/measure.py` `bench_arms`; docs/arms.md):", "", *arms, ""] if arms else []
    head = [
        "# Benchmark",
        "",
        f"`{results['command']}` on {results['started_utc']}; each figure the median of "
        f"{results['config']['repeats']} runs" + (" (QUICK: tiny sizes, figures meaningless)"
                                                   if results["config"]["quick"] else "") + ".",
        "",
    ]
    machine = (f"- machine: {m['nproc']} CPUs usable ({m['cpu_count']} online), {m['cpu_model']}; Python "
               f"{m['python']}, Drake {m['drake']}, NumPy {m['numpy']}, numba {m['numba']}; {m['platform']}")
    tail = [f"- load average (1, 5, 15 min) at start {load['start']}, at end {load['end']}"]
    if "continuous" not in results:  # --arms-only
        return "\n".join([*head, *arms_block, machine, *tail,
                          f"- benchmark wall time {results['benchmark_wall_s']:.0f} s", ""])
    lat = results["controller_update_latency"]
    return "\n".join([
        *head,
        *headline_rows(results),
        "",
        *arms_block,
        "Where the time goes (`drake_anc/studies/profiling.py`):",
        "",
        *profile_rows(results),
        "",
        "Is a cheaper integrator as accurate? (counts, not times):",
        "",
        *integrator_rows(results),
        "",
        machine,
        *tail,
        f"- latency: {lat['calls_per_run']} calls per run over {lat['distinct_inputs']} recorded inputs; the blocks "
        f"and the plain functions agree on the torque to {lat['max_abs_tau_difference']:.1e} N m (the same compiled "
        f"functions behind both: this checks the wiring; tests/controller/test_kinematic_loop.py checks the kernels)",
        f"- kernel compilation is not in any timed figure (each run warms up first; start-up "
        f"{', '.join(f'{s:.2f}' for s in results['continuous']['diagram']['startup_s'])} s)",
        f"- benchmark wall time {results['benchmark_wall_s']:.0f} s",
        "",
    ])


def check_results_destination(out_dir, force: bool) -> Path:
    """Checks, before anything runs, that ``results.md`` and ``results.json``
    can be written into the folder ``out_dir``: refuses an earlier
    benchmark's files there without ``force`` (and, as every app, a place that
    cannot be written).  Writes nothing.  Returns the absolute folder.
    Raises :class:`OutputError`."""
    out_dir = check_report_destination(Path(out_dir), force)
    if out_dir.is_dir():
        for name in RESULT_FILES:
            check_file_destination(out_dir / name, "--out")
        earlier = [name for name in RESULT_FILES if (out_dir / name).exists()]
        if earlier and not force:
            raise OutputError(f"--out {out_dir} already holds {' and '.join(earlier)} (an earlier benchmark); "
                              f"pass --force to replace them, or choose another --out")
    return out_dir


def write_results(results: dict, out_dir: Path, force: bool = False) -> tuple:
    """Writes ``results.md`` and ``results.json`` into ``out_dir`` as one
    change, after checking the folder again (another benchmark may have
    written there since the check): :func:`check_results_destination`.
    Returns their paths."""
    out_dir = make_report_folder(check_results_destination(out_dir, force))
    md, js = (out_dir / name for name in RESULT_FILES)
    atomic_write_many(out_dir, {md.name: markdown(results).encode(),
                                js.name: (json.dumps(results, indent=2, default=float) + "\n").encode()})
    return md, js
