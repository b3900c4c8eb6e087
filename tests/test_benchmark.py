"""apps/benchmark.py end to end at tiny sizes: it runs, prints the table and
writes both files (timings are not judged here)."""

import json
import subprocess
import sys
from pathlib import Path

from drake_anc.benchmark import SAMPLED_CASES

ROOT = Path(__file__).resolve().parents[1]


def test_quick_benchmark_writes_its_table_and_json(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, str(ROOT / "apps" / "benchmark.py"), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "results.md"]  # no temp files left

    table = (out / "results.md").read_text()
    assert table in proc.stdout  # what it prints is what it writes
    assert "| figure | diagram | baseline (plain RK4 loop, no Diagram; same controller functions) | diagram / baseline |" in table
    for label, _ in SAMPLED_CASES:
        assert f"sampled controller, {label}" in table
    for l in (16, 64, 256, 1024):
        assert f"l = {l} " in table

    results = json.loads((out / "results.json").read_text())
    assert results["config"]["quick"] is True
    assert set(results["machine"]) >= {"nproc", "cpu_model", "python", "drake", "numpy"}
    c = results["continuous"]
    for side in ("diagram", "baseline"):
        assert c[side]["wall_s_per_sim_s"] > 0
    assert c["ratio_diagram_to_baseline"] > 0
    assert c["baseline"]["step_s"] in results["config"]["steps"]
    assert all("e1_max_difference_relative" in e for e in c["baseline"]["step_search"])
    latency = results["controller_update_latency"]
    for path in ("plain", "drake", "sampled"):
        assert 0 < latency[path]["median_us"] <= latency[path]["p99_us"]
    assert latency["max_abs_difference_drake_vs_plain"] < 1e-9  # the same update both ways
    assert latency["max_abs_tau_difference_sampled_vs_plain"] < 1e-9  # and the fixed-rate controller's
    rows = results["node_count"]["rows"]
    assert [r["l"] for r in rows] == [16, 64, 256, 1024]
    assert all(r["diagram_us"] > 0 and r["plain_us"] > 0 for r in rows)
    rows = results["sampled_controller"]["rows"]
    assert [r["case"] for r in rows] == [label for label, _ in SAMPLED_CASES]
    for r in rows:
        assert r["wall_s_per_sim_s"] > 0 and r["position_error_rms_m"] > 0
    assert "Where the time goes" in table
    for mode in ("continuous", "sampled_2kHz"):
        profile = results["profile"][mode]
        assert profile["python"]["ms_per_simulated_s"] <= profile["total"]["ms_per_simulated_s"]
    assert {"KinematicLoop", "KinematicParameterEstimator", "RbfWeightAdaptation",
            "AdaptiveNeuralTorqueController", "TaskSpaceTrajectory"} <= set(results["profile"]["continuous"]["systems"])
    assert "SampledAdaptiveNnController" in results["profile"]["sampled_2kHz"]["systems"]
    assert "Is a cheaper integrator as accurate?" in table
    integrators = results["integrators"]["rows"]
    assert integrators[0]["simulator"].startswith("{integration_scheme: runge_kutta3, accuracy: 0.0001,")
    assert all(r["e1_max_error_relative"] >= 0 for r in integrators)
