"""The per-system profile: it times what runs, adds up, and leaves the
classes as they were."""

import numpy as np

from drake_anc import profiling
from drake_anc.kinematic_loop import KinematicLoop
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
    total = sum(s["ms_per_simulated_s"] for s in systems.values())
    np.testing.assert_allclose(total, result["python"]["ms_per_simulated_s"], rtol=1e-9)
    assert 0 < result["python"]["ms_per_simulated_s"] < result["total"]["ms_per_simulated_s"]
    np.testing.assert_allclose(result["python"]["ms_per_simulated_s"] + result["other"]["ms_per_simulated_s"],
                               result["total"]["ms_per_simulated_s"], rtol=1e-9)
