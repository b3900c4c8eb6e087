"""apps/benchmark.py (``drake_anc.studies.benchmark``) end to end at tiny
sizes: it runs, prints the table and writes both files (timings are not
judged here: only that each figure is there, positive where it is a time,
and consistent with its parts); an earlier benchmark's results are replaced
only with ``--force``; docs/apps.md names its options."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app_support import REPO, assert_one_line, patch_everywhere, run_here, tree

from drake_anc.cli.common import EXIT_BAD_INPUT, EXIT_OK
from drake_anc.studies.benchmark.measure import SAMPLED_CASES


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_the_older_checkout_is_timed_alternately_with_this_one(tmp_path):
    """``--compare-with``: each repeat times the older checkout and this one
    in a subprocess of their own, one after the other (here this checkout as
    its own "older" one: the same code both ways), so that the ratio is of
    runs made side by side; each subprocess imported the checkout it was given."""
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, str(ROOT / "apps" / "benchmark.py"), "--quick", "--no-arms", "--repeats",
                           "2", "--compare-with", str(ROOT), "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    older = json.loads((out / "results.json").read_text())["older_checkout"]
    assert older["interleaved_repeats"] == 2 and len(older["rows"]) == 2
    assert older["order"] == ["older", "this", "older", "this"]  # alternated, not one checkout after the other
    for row in older["rows"]:
        assert len(row["runs"]) == len(row["older_runs"]) == 2
        assert row["speedup"] == pytest.approx(np.median(row["older_runs"]) / np.median(row["runs"]))
    assert "(alternated, 2 runs each)" in (out / "results.md").read_text()


@pytest.mark.slow
def test_quick_benchmark_writes_its_table_and_json(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, str(ROOT / "apps" / "benchmark.py"), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "results.md"]  # no temp files left
    table = (out / "results.md").read_text()
    assert table in proc.stdout  # what it prints is what it writes
    for label, _ in SAMPLED_CASES:
        assert f"fixed-rate controller, {label}" in table
    assert "x the floor" in table and "Where the time goes" in table and "Is a cheaper integrator" in table

    results = json.loads((out / "results.json").read_text())
    assert results["config"]["quick"] is True
    assert set(results["machine"]) >= {"nproc", "cpu_model", "python", "drake", "numpy"}
    c = results["continuous"]
    d, f = c["diagram"], c["floor"]
    assert d["realtime_factor"] == pytest.approx(1.0 / d["wall_s_per_sim_s"])
    assert d["us_per_derivative_evaluation"] == pytest.approx(
        d["wall_s_per_sim_s"] / d["derivative_evaluations_per_sim_s"] * 1e6)
    assert f["ratio_diagram_to_floor"] == pytest.approx(d["us_per_derivative_evaluation"] / f["us_per_derivative_evaluation"])
    assert f["fixed_steps"] == pytest.approx(d["steps_per_sim_s"] * c["sim_seconds"], rel=0.05)
    assert all(r["derivative_evaluations"] >= 3 * f["fixed_steps"] for r in f["runs"])  # RK3: 3 per step
    assert c["baseline"]["step_s"] in results["config"]["steps"]
    assert all("e1_max_difference_relative" in e for e in c["baseline"]["step_search"])
    assert all(s < 30 for s in d["startup_s"])  # warmed up (compilation, if any, is not in the timed figures)
    latency = results["controller_update_latency"]
    for path in ("plain", "drake"):
        assert 0 < latency[path]["median_us"] <= latency[path]["p99_us"]
    assert latency["max_abs_tau_difference"] < 1e-9  # the same update both ways
    rows = results["node_count"]["rows"]
    assert [r["l"] for r in rows] == [16, 64]
    assert rows[1]["ratio_to_l64"] == 1.0
    rows = results["sampled_controller"]["rows"]
    assert [r["case"] for r in rows] == [label for label, _ in SAMPLED_CASES]
    for r in rows:
        assert r["realtime_factor"] == pytest.approx(1.0 / r["wall_s_per_sim_s"])
        assert math.isfinite(r["max_position_error_difference_m"])
    assert rows[0]["h_lambda"] == pytest.approx(1.36, abs=0.01)  # 2 kHz, the default gains
    assert rows[1]["h_lambda"] == pytest.approx(1.0, abs=1e-6)  # the rate-aware cap
    for mode in ("continuous", "sampled_2kHz"):
        profile = results["profile"][mode]
        assert profile["python"]["ms_per_simulated_s"] <= profile["total"]["ms_per_simulated_s"]
    integrators = results["integrators"]["rows"]
    assert integrators[0]["simulator"].startswith("{integration_scheme: runge_kutta3, accuracy: 0.0001,")
    assert all(r["e1_max_error_relative"] > 0 for r in integrators)


# ---------------------------------------------------------------- no silent overwrite; the options documented

@pytest.fixture
def fake_benchmark(monkeypatch):
    """The benchmark's measurement and table replaced (what is tested is
    where the files go); ``ran`` counts the measurements."""
    import drake_anc.cli.benchmark  # noqa: F401 - loaded, so that its bindings are patched too
    import drake_anc.studies.benchmark.report as report
    ran = []

    def run_benchmark(cfg, log=print):
        ran.append(cfg)
        return {"figure": len(ran)}
    patch_everywhere(monkeypatch, "drake_anc.studies.benchmark", "run_benchmark", run_benchmark)
    patch_everywhere(monkeypatch, report, "markdown", lambda results: f"table {results['figure']}\n")
    return ran


def test_benchmark_does_not_replace_an_earlier_benchmark_without_force(capsys, tmp_path, fake_benchmark):
    out = tmp_path / "bench"
    code, text, err = run_here(capsys, "benchmark", "--quick", "--out", out)
    assert code == EXIT_OK, err
    assert (out / "results.md").read_text() == "table 1\n" and json.loads((out / "results.json").read_text()) == \
        {"figure": 1}
    before = tree(out)
    code, text, err = run_here(capsys, "benchmark", "--quick", "--out", out)
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, f"--out {out}", "results.md and results.json", "--force")
    assert len(fake_benchmark) == 1, "the benchmark ran although its results could not be written"
    assert tree(out) == before
    code, text, err = run_here(capsys, "benchmark", "--quick", "--out", out, "--force")
    assert code == EXIT_OK, err
    assert (out / "results.md").read_text() == "table 2\n"
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "results.md"]


def test_benchmark_checks_its_folder_again_before_writing(capsys, tmp_path, fake_benchmark, monkeypatch):
    """Another benchmark wrote there while this one ran: kept."""
    import drake_anc.studies.benchmark as benchmark
    out = tmp_path / "bench"
    run = benchmark.run_benchmark

    def meanwhile(cfg, log=print):
        out.mkdir()
        (out / "results.md").write_text("the other benchmark's\n")
        return run(cfg, log)
    patch_everywhere(monkeypatch, benchmark, "run_benchmark", meanwhile)
    code, _, err = run_here(capsys, "benchmark", "--quick", "--out", out)
    assert code == EXIT_BAD_INPUT
    assert_one_line(err, "already holds results.md", "--force")
    assert sorted(p.name for p in out.iterdir()) == ["results.md"]
    assert (out / "results.md").read_text() == "the other benchmark's\n"


def test_apps_md_names_compares_default_scenarios_and_the_benchmarks_options(capsys):
    import re

    from drake_anc.studies.compare import SCENARIOS
    text = (REPO / "docs" / "apps.md").read_text()
    assert f"(default `{' '.join(SCENARIOS)}`)" in text
    code, help_text, _ = run_here(capsys, "benchmark", "--help")
    assert code == EXIT_OK
    # every option of the benchmark, as its --help lists them (an option's line starts with two spaces)
    flags = {flag for line in help_text.splitlines() if re.match(r"^  -", line)
             for flag in re.findall(r"(?<![\w-])--[a-z][\w-]*", re.split(r"\s{2,}", line.strip())[0])}
    assert {"--quick", "--out", "--force", "--debug"} <= flags  # the help was read
    section = text[text.index("## benchmark"):]
    for flag in sorted(flags - {"--help"}):
        assert f"`{flag}" in section, flag
