"""A ``!Streamed`` trajectory over LCM: the controller side takes its targets
from ``<prefix>_TARGET`` (``TargetSubscriber`` into the trajectory block's
``target`` input, read at each sample), under drake-franka-driver's protocol,
both sides in one process (``franka_support.InProcess``)."""

import numpy as np

from franka_support import PANDA_MOCAP, InProcess

from drake_anc.hardware import franka_driver as fd
from drake_anc.hardware.controller_side import build_controller_diagram
from drake_anc.hardware.target_stream import encode_target
from drake_anc.resolution import resolve
from drake_anc.scenario import load_scenario

#: panda_mocap's arm and sensor, its trajectory a stream at 0.1 m/s.
STREAMED = PANDA_MOCAP.format(duration=2.0, disturbance=0.0, network="false").split("trajectory: !Sinusoid")[0] + \
    "trajectory: !Streamed\n  max_velocity: 0.1\ncontroller: !AdaptiveNn\n" + \
    PANDA_MOCAP.format(duration=2.0, disturbance=0.0, network="false").split("controller: !AdaptiveNn\n")[1]


def test_the_controller_diagram_of_a_streamed_trajectory_takes_its_targets():
    scenario = load_scenario(data=STREAMED)
    assert build_controller_diagram(resolve(scenario)).HasInputPort("target")
    plain = load_scenario(data=PANDA_MOCAP.format(duration=2.0, disturbance=0.0, network="false"))
    assert not build_controller_diagram(resolve(plain)).HasInputPort("target")


def test_a_target_streamed_over_lcm_moves_the_reference_and_the_arm_follows():
    """No target for 0.1 s: the reference holds the latched start; then one
    target 5 cm away (in the sensor's frame, the controller's task frame):
    the reference goes there within the stream's 0.1 m/s and ends on it, the
    arm follows (its kinematics 30 % off and adapting, it passes the target
    by 20 mm at 1.5 s and is 3.0 mm from it at 3 s: within 5 mm asked), the
    target counted as taken."""
    scenario = load_scenario(data=STREAMED.replace("duration: 2.0", "duration: 3.0"))
    rig = InProcess(scenario)
    node, side = rig.node, rig.side
    assert node.targets is not None and node.targets.channel == "PANDA_TARGET"
    side.initialize()
    pd, start = [], None
    for tick in range(3000):
        k = int(side.loop.state_vector(side.loop_context())[side.loop._x.tick])
        rig.now = rig.clock_offset + k * fd.PERIOD
        if tick == 100:
            start = node.step.trajectory_states()[1].copy()  # the latched start pose [p_SE; q_SE]
            np.testing.assert_allclose(node.step.reference_position(), start[:3], atol=1e-12)
            goal = start.copy()
            goal[1] += 0.05
            rig.lcm.Publish("PANDA_TARGET", encode_target(int(rig.now * 1e6), goal))
        if side.step() == 0:
            break
        if node.k_last is not None:
            pd.append(node.step.reference_position().copy())
    pd = np.array(pd)
    assert node.targets.counts["taken"] == 1 and node.report()["targets"]["taken"] == 1
    assert np.max(np.abs(np.diff(pd, axis=0))) <= 0.1 * fd.PERIOD * (1 + 1e-9)  # the stream's velocity limit
    np.testing.assert_allclose(pd[-1], goal[:3], atol=1e-9)
    t_log, p_log = rig.tool_positions()
    assert np.linalg.norm(p_log[-1] - goal[:3]) < 5e-3 and np.linalg.norm(p_log[-1] - start[:3]) > 0.045, p_log[-1]
    assert side.report()["control_ended"] is None
