"""One way through the code: a scenario is loaded, resolved once, then built
and run; the builders never go back to checking (docs/architecture.md)."""

import pytest

import drake_anc
from app_support import QUICK, patch_everywhere, run_here
from drake_anc import resolution, scenario
from drake_anc.cli.common import EXIT_OK
from drake_anc.resolution import robot_model


def test_after_resolve_nothing_checks_or_resolves_again(monkeypatch):
    resolved = drake_anc.resolve(drake_anc.load_scenario(data="duration: 0.05"))

    def forbidden(*args, **kwargs):
        raise AssertionError("checked again after resolve")
    for module, name in ((scenario, "validate"), (resolution, "resolve"), (robot_model, "resolve_robot"),
                         (resolution, "sampling_rule")):
        patch_everywhere(monkeypatch, module, name, forbidden)
    result = drake_anc.simulate(resolved)
    assert not result.diverged and result.simulated_time == pytest.approx(0.05)


def test_the_simulate_app_resolves_once_and_then_only_builds_and_runs(monkeypatch, capsys, tmp_path):
    """The app's way, apps/simulate.py to the Simulator: loaded, resolved once,
    and after that no check or resolution of the scenario runs (the run
    folder written, the run simulated)."""
    calls, after = [], []
    real_resolve = resolution.resolve

    def resolve_once(*args, **kwargs):
        calls.append("resolve")
        if after:
            raise AssertionError("resolved again")
        try:
            return real_resolve(*args, **kwargs)
        finally:
            after.append(True)

    def not_after_resolve(name, original):
        def check(*args, **kwargs):
            if after:
                calls.append(name)
                raise AssertionError(f"{name} after resolve")
            return original(*args, **kwargs)
        return check
    for module, name in ((scenario, "validate"), (robot_model, "resolve_robot"), (resolution, "sampling_rule")):
        patch_everywhere(monkeypatch, module, name, not_after_resolve(name, getattr(module, name)))
    patch_everywhere(monkeypatch, resolution, "resolve", resolve_once)
    out = tmp_path / "run"
    code, _, err = run_here(capsys, "simulate", "--scenario", "section_v", *QUICK["simulate"], "--out", out)
    assert (code, calls) == (EXIT_OK, ["resolve"]), err
    assert (out / "summary.json").is_file() and (out / "logs.npz").is_file()


@pytest.mark.parametrize("builder", ["build_closed_loop", "simulate", "make_station"])
def test_a_builder_given_a_scenario_says_to_resolve_it_first(builder):
    with pytest.raises(TypeError, match=r"ResolvedScenario \(drake_anc\.resolve\(scenario\)\)"):
        getattr(drake_anc, builder)(drake_anc.load_scenario())


def test_resolve_leaves_the_loaded_scenario_as_it_was():
    loaded = drake_anc.load_scenario(data="trajectory: {orientation: {wxyz: [0, 0.6, 0.8, 0.0000001]}}")
    before = drake_anc.dump_scenario(loaded)
    resolved = drake_anc.resolve(loaded)
    assert drake_anc.dump_scenario(loaded) == before
    assert resolved.scenario is not loaded and resolved.scenario.robot.initial_positions is not None
    with pytest.raises(AttributeError):  # frozen
        resolved.station_period = 1.0
