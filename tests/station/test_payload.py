"""The payload picked up mid-run (``robot.pickup``): a point mass welded to
the tool, zero until its time, in the station's plant only; the run applies
it at its time exactly."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram

from drake_anc.closed_loop import build_closed_loop
from drake_anc.resolution import resolve
from drake_anc.run import simulate_closed_loop
from drake_anc.scenario import load_scenario
from drake_anc.station import make_station

MASS, POSITION, TIME = 2.0, [0.02, -0.01, 0.05], 0.1234
QUIET = "robot: {disturbance_scale: 0.0, friction_scale: 0.0, actuation: %s, %s}\n"
PICKUP = f"pickup: {{mass: {MASS}, position: {POSITION}, time: {TIME}}}"


def resolved_with(convention="joint_torque", pickup=PICKUP, controller=""):
    return resolve(load_scenario(data=QUIET % (convention, pickup) + controller), warn=False)


def payload_jacobian(plant, plant_context, resolved):
    """``J_v`` of the payload's point (translational, in the world)."""
    return plant.CalcJacobianTranslationalVelocity(
        plant_context, JacobianWrtVariable.kV, plant.GetFrameByName(resolved.robot.config.end_effector_frame),
        np.asarray(POSITION, dtype=float), plant.world_frame(), plant.world_frame())


@pytest.mark.parametrize("time_step", [0.0, 1e-3])
def test_the_payload_is_the_point_masss_gravity_and_inertia_from_its_pickup(time_step, rng):
    resolved = resolved_with()
    station = make_station(resolved, time_step=time_step)
    assert station.pickup == (TIME, MASS)
    context = station.CreateDefaultContext()
    plant = station.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    body = plant.GetBodyByName("pickup_payload")
    theta = resolved.robot.initial_positions + rng.uniform(-0.5, 0.5, 6)
    plant.SetPositions(plant_context, theta)
    arm = resolved.robot.make_plant(payload=True)  # the arm alone
    arm_context = arm.CreateDefaultContext()
    arm.SetPositions(arm_context, theta)

    assert body.get_mass(plant_context) == 0.0
    g_before, M_before = plant.CalcGravityGeneralizedForces(plant_context), plant.CalcMassMatrix(plant_context)
    np.testing.assert_allclose(g_before, arm.CalcGravityGeneralizedForces(arm_context), rtol=0, atol=1e-12)
    np.testing.assert_allclose(M_before, arm.CalcMassMatrix(arm_context), rtol=0, atol=1e-12)

    station.set_payload_mass(context, MASS)
    assert body.get_mass(plant_context) == MASS
    J = payload_jacobian(plant, plant_context, resolved)
    gravity = plant.gravity_field().gravity_vector()
    np.testing.assert_allclose(plant.CalcGravityGeneralizedForces(plant_context) - g_before, J.T @ (MASS * gravity),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.CalcMassMatrix(plant_context) - M_before, MASS * J.T @ J, rtol=0, atol=1e-12)
    # the plant's own context works too
    station.set_payload_mass(plant_context, 0.5)
    assert body.get_mass(plant_context) == 0.5


@pytest.mark.parametrize("time_step", [0.0, 1e-3])
def test_an_arm_holding_itself_sags_under_the_payload_it_does_not_know(time_step):
    """The gravity-excluded arm's own compensation is of the arm alone: held
    exactly until the pick-up, then the payload's weight accelerates it,
    from rest, as the plant's dynamics say."""
    resolved = resolved_with("gravity_excluded")
    station = make_station(resolved, time_step=time_step)
    context = station.CreateDefaultContext()
    station.GetInputPort("actuation").FixValue(context, np.zeros(6))
    simulator = Simulator(station, context)
    simulator.AdvanceTo(TIME)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    assert np.max(np.abs(plant.GetVelocities(plant_context))) < 1e-12
    compensation = station.GetSubsystemByName("gravity").GetOutputPort("gravity_torque")
    held = compensation.Eval(station.GetSubsystemByName("gravity").GetMyContextFromRoot(context)).copy()

    station.set_payload_mass(context, MASS)
    np.testing.assert_array_equal(
        compensation.Eval(station.GetSubsystemByName("gravity").GetMyContextFromRoot(context)), held)
    weight = payload_jacobian(plant, plant_context, resolved).T @ (MASS * plant.gravity_field().gravity_vector())
    M = plant.CalcMassMatrix(plant_context)
    if time_step == 0.0:
        vdot = plant.EvalTimeDerivatives(plant_context).CopyToVector()[6:]
        np.testing.assert_allclose(vdot, np.linalg.solve(M, weight), rtol=0, atol=1e-9)
    else:  # one step from rest, the joint damping D implicit: (M + h D) v1 = h J^T m g
        D = np.diag([plant.GetJointByName(name).default_damping() for name in resolved.robot.joint_names])
        # the first step at or after the pick-up (TIME is not on the grid)
        simulator.AdvanceTo((np.ceil(TIME / time_step) + 0.5) * time_step)
        np.testing.assert_allclose(plant.GetVelocities(plant_context),
                                   time_step * np.linalg.solve(M + time_step * D, weight), rtol=0, atol=1e-9)
    simulator.AdvanceTo(TIME + 0.05)
    assert np.max(np.abs(plant.GetVelocities(plant_context))) > 0.05


CONTROLLERS = ["controller: !ComputedTorque {}\n", "controller: !JointPdGravity {}\n",
               "controller: !AdaptiveNn {sample_rate_hz: 2000}\n"]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_no_controller_sees_the_payload(controller):
    """The payload's mass set in the run's context changes the station's
    dynamics and nothing any controller computes."""
    loop = build_closed_loop(resolved_with(controller=controller))
    context = loop.diagram.CreateDefaultContext()
    station_context = loop.station.GetMyContextFromRoot(context)
    plant_context = loop.plant.GetMyContextFromRoot(context)
    command = loop.station.GetInputPort("actuation")
    before = command.Eval(station_context).copy()
    g = loop.plant.CalcGravityGeneralizedForces(plant_context).copy()
    loop.station.set_payload_mass(context, MASS)
    assert np.max(np.abs(loop.plant.CalcGravityGeneralizedForces(plant_context) - g)) > 1.0
    np.testing.assert_array_equal(command.Eval(station_context), before)
    plants = plants_in(loop.diagram)
    assert plants.pop(id(loop.plant))[1].HasBodyNamed("pickup_payload")  # the walk finds the station's plant
    # the baselines model the arm on a plant of their own, the paper's controller on none
    assert len(plants) == (0 if "AdaptiveNn" in controller else 1), sorted(name for name, _ in plants.values())
    for name, plant in plants.values():  # and no other plant has the body
        assert not plant.HasBodyNamed("pickup_payload"), name


def plants_in(diagram):
    """Every ``MultibodyPlant`` in ``diagram`` and its sub-diagrams, as a
    system or held by one (a controller's own model), by ``id``: (the name of
    the system holding it, the plant)."""
    found = {}
    for system in diagram.GetSystems():
        held = [system] + [v for v in vars(system).values() if isinstance(v, MultibodyPlant)]
        for plant in held:
            if isinstance(plant, MultibodyPlant):
                found.setdefault(id(plant), (system.get_name(), plant))
        if isinstance(system, Diagram):
            for key, value in plants_in(system).items():
                found.setdefault(key, value)
    return found


def test_without_a_pickup_there_is_no_payload_body():
    station = make_station(resolved_with(pickup=""))
    assert station.pickup is None and not station.plant.HasBodyNamed("pickup_payload")


@pytest.mark.parametrize("controller", ["", "controller: !AdaptiveNn {sample_rate_hz: 2000}\n"],
                         ids=["continuous", "2 kHz"])
def test_the_run_picks_the_payload_up_at_its_time(controller):
    base = "duration: 0.2\nlog_period: 0.001\n" + controller
    runs, calls = {}, []
    for pickup in (PICKUP, ""):
        resolved = resolve(load_scenario(data=base + QUIET % ("joint_torque", pickup)), warn=False)
        loop = build_closed_loop(resolved)
        if pickup:
            set_mass = loop.station.set_payload_mass

            def recorded(context, mass, plant=loop.plant, set_mass=set_mass):
                body = plant.GetBodyByName("pickup_payload")
                plant_context = plant.GetMyContextFromRoot(context)
                before = body.get_mass(plant_context)
                set_mass(context, mass)
                calls.append((context.get_time(), before, body.get_mass(plant_context)))
            loop.station.set_payload_mass = recorded
        result = simulate_closed_loop(loop, chunks=7)
        assert not result.diverged, result.divergence
        assert result.simulated_time == pytest.approx(0.2, abs=1e-12)
        runs[bool(pickup)] = result.logs
    assert calls == [(TIME, 0.0, MASS)]  # once, at its time exactly, from nothing to the mass
    with_payload, without = runs[True], runs[False]
    t = with_payload["t"]
    np.testing.assert_array_equal(t, without["t"])
    before, after = t <= TIME, t > TIME + 0.01
    np.testing.assert_allclose(with_payload["plant_state"][before], without["plant_state"][before],
                               rtol=0, atol=1e-12)
    assert np.max(np.abs(with_payload["plant_state"][after] - without["plant_state"][after])) > 1e-6
