"""The benchmark's arm rows (``studies.benchmark.measure.bench_arms``): the
recipes are the recipe of docs/arms.md and nothing more, each row's ratios
are its own figures over Section V's of the same run, the fitted gains keep
``lambda_max`` along the design path within Section V's budget, and an arm
the project refuses is a row saying why (short runs: the figures are checked
for consistency, not for speed)."""

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from app_support import REPO, assert_one_line, run_here

import drake_anc
from drake_anc.cli.common import EXIT_BAD_INPUT
from drake_anc.scenario import ScenarioError
from drake_anc.studies.benchmark.measure import ARM_RECIPES, BenchmarkConfig, bench_arms


def test_each_recipe_writes_only_the_model_its_frame_and_the_start_pose():
    labels = [label for label, _ in ARM_RECIPES]
    assert len(set(labels)) == len(labels)
    for label, text in ARM_RECIPES:
        data = yaml.safe_load(text)
        assert list(data) == ["robot"], label
        assert set(data["robot"]) == {"model", "end_effector_frame", "initial_positions"}, label
        assert data["robot"]["model"].startswith("package://example-robot-data/robots/"), label
    for arm in ("UR3", "UR5", "UR10", "Panda", "xArm7", "z1"):
        assert any(arm in label for label in labels), arm


#: The recipes the project refuses, and the reason their one line gives.
REFUSED = {"Kinova Jaco2": r"^robot\.model: .*kinova\.urdf' could not be parsed: .*Material 'carbon_fiber' was "
                           r"previously defined",
           "SO-100": r"^robot\.model: .*so100\.urdf' has 5 joint\(s\) on the chain to 'gripper' .*needs at least 6"}


def table_models():
    """The model files of docs/arms.md's table of arms from the recipe (its
    rows after the two shipped scenarios')."""
    text = (REPO / "docs" / "arms.md").read_text()
    start = text.index("| arm (example-robot-data file; frame) |")
    lines = text[start:].splitlines()[2:]  # after the header and its rule, up to the table's end
    rows = lines[:next((i for i, line in enumerate(lines) if not line.startswith("| ")), len(lines))]
    first = [row.split(" | ")[0] for row in rows]
    assert len(first) >= 10, first
    return {Path(m).name for cell in first if "scenarios/" not in cell and "Section V" not in cell
            for m in re.findall(r"[\w./-]+\.urdf", cell)}


def test_the_table_of_arms_is_the_recipes():
    assert table_models() == {Path(yaml.safe_load(text)["robot"]["model"]).name for _, text in ARM_RECIPES}


@pytest.mark.parametrize("label, text", ARM_RECIPES, ids=[label for label, _ in ARM_RECIPES])
def test_each_recipe_runs_as_written_or_is_refused_in_one_line(label, text):
    """The recipe alone (model, frame, start pose): every per-joint and
    per-parameter default sized to the arm (K1 and dM1 per joint, the
    estimate, its box and the estimator's gain per uncertain parameter) and
    0.2 s simulated; the two arms the project refuses say why in one line."""
    scenario = drake_anc.load_scenario(data=text + "duration: 0.2\n")
    refused = next((words for arm, words in REFUSED.items() if label.startswith(arm)), None)
    if refused is not None:
        with pytest.raises(ScenarioError, match=refused) as e:
            drake_anc.resolve(scenario)
        assert "\n" not in str(e.value)
        return
    resolved = drake_anc.resolve(scenario, warn=False)
    n, m = resolved.robot.n, resolved.robot.chain.num_parameters
    c, kp = resolved.controller, resolved.scenario.robot.kinematic_parameters
    assert n == len(yaml.safe_load(text)["robot"]["initial_positions"]) and m >= 4
    assert (len(c.K1), len(c.robust_bound)) == (n, n)
    assert [len(v) for v in (kp.initial_estimate, kp.lower, kp.upper, c.estimator.gain)] == [m] * 4
    assert any(note.startswith("controller: K1 = ") for note in resolved.notes)
    result = drake_anc.simulate(resolved)
    assert not result.diverged, result.divergence
    assert result.simulated_time == pytest.approx(0.2)
    assert np.all(np.isfinite(result.logs["tau"]))


@pytest.mark.slow
def test_arm_rows_against_section_v_in_the_same_run():
    recipes = dict(ARM_RECIPES)
    ur5 = next(label for label in recipes if label.startswith("UR5 (ur5_robot"))
    so100 = next(label for label in recipes if label.startswith("SO-100"))
    cfg = BenchmarkConfig(repeats=1, arms=("ur5",), arm_recipes=((ur5, recipes[ur5]), (so100, recipes[so100])),
                          arm_seconds=0.2)
    out = bench_arms(cfg, log=lambda message: None)
    rows = out["rows"]
    assert [r["arm"] for r in rows] == ["PUMA 560, Section V", "shipped scenarios/ur5.yaml", ur5, so100]
    puma, shipped, recipe, refused = rows
    assert out["sim_seconds"] == 0.2 and all(r["runs"][0]["simulated_s"] == pytest.approx(0.2) for r in rows[:3])
    for r in rows[:3]:
        assert r["steps_ratio_to_section_v"] == pytest.approx(r["steps_per_sim_s"] / puma["steps_per_sim_s"])
        assert r["wall_ratio_to_section_v"] == pytest.approx(r["wall_s_per_sim_s"] / puma["wall_s_per_sim_s"])
        assert r["lambda_ratio_to_budget"] == pytest.approx(r["lambda_max_run"] / out["budget_per_s"])
        assert r["position_error_after_5s_m"] is None  # a 0.2 s run has no samples after 5 s
        assert r["lambda_max_damping_alone"] < r["lambda_max_run"]
    assert puma["steps_ratio_to_section_v"] == 1.0
    # Section V's loop is as stiff all along its path: its budget
    assert puma["lambda_design_ratio_to_budget"] == pytest.approx(1.0, rel=1e-3)
    # the gains fitted along the design path keep it within the budget; the shipped UR5's are its own
    assert recipe["robust_epsilon"] != 0.5 and recipe["lambda_design_ratio_to_budget"] <= 1.0 + 1e-9
    assert shipped["K1"] == [20.0, 20.0, 20.0, 18.0, 20.0, 2.0] and shipped["robust_epsilon"] == 0.5
    assert any(note.startswith("controller: K1 = ") for note in recipe["notes"])
    assert set(refused) == {"arm", "source", "failed"}
    assert "robot.model" in refused["failed"] and "5 joint(s)" in refused["failed"]


@pytest.mark.parametrize("argv, words", [
    (["--no-arms", "--arms-only"], ["--no-arms", "--arms-only"]),
    (["--arms-only", "--compare-with", str(REPO)], ["--arms-only", "--compare-with"]),
    (["--arm-seconds", "0"], ["--arm-seconds", "must be > 0"]),
])
def test_bad_arm_options_are_one_line(capsys, tmp_path, argv, words):
    code, out, err = run_here(capsys, "benchmark", *argv, "--out", tmp_path / "bench")
    assert code == EXIT_BAD_INPUT and out == ""
    assert_one_line(err, *words)
    assert not (tmp_path / "bench").exists()
