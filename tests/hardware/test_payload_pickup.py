"""The robot sides over LCM pick ``robot.pickup``'s payload up at its time
(``robot_side.PayloadPickup``), as the in-diagram run does; before, the arm
over LCM never felt it."""

import numpy as np
from franka_support import PANDA_QUIET
from pydrake.lcm import DrakeLcm

from drake_anc.hardware import franka_driver as fd
from drake_anc.hardware.robot_side import RobotSideConfig, build_robot_side
from drake_anc.scenario import load_scenario

#: The quiet Panda for 0.3 s, 2 kg picked up at 50 ms.
PANDA_PICKUP = (PANDA_QUIET.replace("duration: 2.0", "duration: 0.3")
                + "  pickup: {mass: 2.0, position: [0.0, 0.0, 0.05], time: 0.05}\n")


def payload_mass(side):
    plant = side.station.plant
    context = plant.GetMyContextFromRoot(side.simulator.get_context())
    return plant.GetBodyByName("pickup_payload").get_mass(context)


def test_the_franka_side_picks_the_payload_up_at_its_time_and_the_arm_sags():
    """drake-franka-driver's arm without a controller (gravity compensation
    of its own model, which knows no picked-up load, and damping) holds its
    start exactly until the pick-up at 50 ms, then sags under the 2 kg."""
    side = fd.build_franka_side(load_scenario(data=PANDA_PICKUP), DrakeLcm("memq://"), realtime=False,
                                telemetry=False)
    assert side.step(50) == 50  # ticks at 0 .. 49 ms
    assert payload_mass(side) == 0.0
    assert side.step(1) == 1
    assert payload_mass(side) == 2.0
    assert side.step(200) == 200
    logs = side.logs()
    t, v = logs["t"], logs["plant_state"][:, 7:]
    assert np.abs(v[t <= 0.05]).max() < 1e-9
    assert np.abs(v[t >= 0.1]).max() > 1e-2  # the shoulder and elbow give way under m g


def test_the_robot_side_of_the_other_protocol_picks_it_up_too():
    """The default protocol's robot side (no controller awaited): no payload
    until the pick-up's time, the 2 kg from it on (set when the run reaches
    50 ms, before the step after it)."""
    side = build_robot_side(load_scenario(data=PANDA_PICKUP), DrakeLcm("memq://"),
                            RobotSideConfig(wait_for_controller=False), realtime=False, telemetry=False)
    side.run(0.0499)
    assert payload_mass(side) == 0.0 and side.pickup.pending == (0.05, 2.0)
    side.run(0.0501)
    assert payload_mass(side) == 2.0 and side.pickup.pending is None
    side.run(0.3)
    assert payload_mass(side) == 2.0
