"""The per-system profile: it times what runs, changes nothing the run
does, and leaves the classes as they were."""

from drake_anc import profiling
from drake_anc.diagram import build_closed_loop
from drake_anc.kinematic_loop import KinematicLoop
from drake_anc.run import simulate_closed_loop
from drake_anc.scenario import load_scenario


def test_profile_times_every_python_system_and_restores_the_classes():
    before = dict(vars(KinematicLoop))
    result = profiling.profile_systems(load_scenario(data="duration: 0.05\n"))
    assert dict(vars(KinematicLoop)) == before  # instrumentation removed
    systems = result["systems"]
    assert {"TaskSpaceTrajectory", "EndEffectorPoseSensor", "KinematicLoop", "KinematicParameterEstimator",
            "RbfBasis", "RbfWeightAdaptation", "AdaptiveNeuralTorqueController",
            "JointFrictionAndDisturbance", "DivergenceMonitor"} == set(systems)
    # Each system with continuous state or on the torque path runs once per evaluation
    # (a little more: the loggers and the monitor also evaluate ports).
    for name in ("KinematicLoop", "KinematicParameterEstimator", "RbfWeightAdaptation",
                 "AdaptiveNeuralTorqueController"):
        assert 1.0 <= systems[name]["calls_per_evaluation"] < 8.0
    assert all(s["us_per_evaluation"] > 0 for s in systems.values())
    assert 0 < result["python"]["ms_per_simulated_s"] < result["total"]["ms_per_simulated_s"]
    # Timing changes nothing the simulation does: the same run, untimed, takes
    # the same integration steps.
    plain = simulate_closed_loop(build_closed_loop(load_scenario(data="duration: 0.05\n")))
    assert plain.extras["derivative_evaluations"] == result["derivative_evaluations"]
