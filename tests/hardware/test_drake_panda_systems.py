"""The controller against a robot side built from Drake's own
``PandaStatusSender`` and ``PandaCommandReceiver`` (the messages as Drake
itself writes and reads them, through its C++ serializers), in one process
over ``memq://``: this package's protocol, whose status is the fields
Drake's sender fills.  drake-franka-driver's protocol does not apply: Drake's
sender leaves ``robot_utime`` at 0, the arm's clock that protocol runs on."""

import numpy as np
import pytest
from drake import lcmt_panda_command, lcmt_panda_status
from pydrake.lcm import DrakeLcm
from pydrake.manipulation import PandaCommandReceiver, PandaControlMode, PandaStatusSender
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, LogVectorOutput

import drake_anc
from drake_anc.hardware.controller_side import ControllerNode, ControllerSideConfig
from drake_anc.hardware.messages import decode_status, encode_pose
from drake_anc.station import make_station

H = 1e-3


class PosePublisher(LeafSystem):
    """The measured tool pose on ``<prefix>_MEASURED_POSE`` every ``period``,
    stamped with the status's ``utime`` (what this package's robot side sends beside it)."""

    def __init__(self, lcm, channel, period):
        super().__init__()
        self._lcm, self._channel = lcm, channel
        self._pose = self.DeclareVectorInputPort("pose", 7)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)

    def _publish(self, context):
        self._lcm.Publish(self._channel, encode_pose(int(round(context.get_time() * 1e6)), self._pose.Eval(context)))


def drake_robot_side(resolved, lcm, statuses):
    """The station of ``resolved`` driven by Drake's ``PandaCommandReceiver``
    (torque mode) and reported by its ``PandaStatusSender``, both on ``lcm``
    through ``LcmSubscriberSystem`` / ``LcmPublisherSystem`` with Drake's C++
    serializers, at 1 kHz; ``statuses`` collects what Drake published."""
    n = resolved.robot.n
    b = DiagramBuilder()
    bus = b.AddSystem(LcmInterfaceSystem(lcm))
    station = b.AddNamedSystem("station", make_station(resolved, time_step=H))
    split = b.AddSystem(Demultiplexer([n, n]))
    b.Connect(station.GetOutputPort("joint_state"), split.get_input_port(0))
    commands = b.AddSystem(LcmSubscriberSystem.Make("PANDA_COMMAND", lcmt_panda_command, bus, use_cpp_serializer=True))
    receiver = b.AddNamedSystem("receiver", PandaCommandReceiver(n, PandaControlMode.kTorque))
    b.Connect(commands.get_output_port(), receiver.GetInputPort("lcmt_panda_command"))
    b.Connect(split.get_output_port(0), receiver.GetInputPort("position_measured"))
    b.Connect(receiver.GetOutputPort("torque"), station.GetInputPort("actuation"))
    sender = b.AddSystem(PandaStatusSender(n))
    zero = b.AddSystem(ConstantVectorSource(np.zeros(n)))
    for name in ("position_commanded", "velocity_commanded", "acceleration_commanded", "torque_measured",
                 "torque_external"):
        b.Connect(zero.get_output_port(), sender.GetInputPort(name))
    b.Connect(split.get_output_port(0), sender.GetInputPort("position_measured"))
    b.Connect(split.get_output_port(1), sender.GetInputPort("velocity_measured"))
    b.Connect(receiver.GetOutputPort("torque"), sender.GetInputPort("torque_commanded"))
    status = b.AddSystem(LcmPublisherSystem.Make("PANDA_STATUS", lcmt_panda_status, lcm, publish_period=H,
                                                 use_cpp_serializer=True))
    b.Connect(sender.get_output_port(0), status.get_input_port())
    pose = b.AddSystem(PosePublisher(lcm, "PANDA_MEASURED_POSE", H))
    b.Connect(station.GetOutputPort("measured_pose"), pose.get_input_port(0))
    log = LogVectorOutput(station.GetOutputPort("measured_pose"), b, publish_period=0.005)
    lcm.Subscribe("PANDA_STATUS", statuses.append)
    return b.Build(), log


@pytest.mark.slow
def test_section_v_runs_against_drakes_own_panda_status_sender_and_command_receiver():
    """Section V at 1 kHz, 1 s: every status Drake wrote decodes (its utime
    on the grid, its robot_utime 0), the controller answers all but a few
    (measured: 12 missed and 24 unpaired in 2000, the order in which one
    process pumps LCM), the receiver applies the controller's last command as sent, and the arm
    stays within 1 mm of the in-diagram fixed-rate run."""
    s = drake_anc.load_scenario("section_v")
    s.duration = 1.0
    lcm = DrakeLcm("memq://")
    node = ControllerNode(s, lcm, ControllerSideConfig())
    statuses = []
    diagram, log = drake_robot_side(drake_anc.resolve(s), lcm, statuses)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(s.duration)
    assert node.refused is None and node.failed is None
    assert node.counts["updates"] >= 950 and node.counts["bad_status"] == 0
    decoded = [decode_status(data) for data in statuses]
    assert len(decoded) >= 1000 and all(d.utime % 1000 == 0 for d in decoded)
    assert all(lcmt_panda_status.decode(data).robot_utime == 0 for data in statuses[:10])
    receiver = diagram.GetSubsystemByName("receiver")
    applied = receiver.GetOutputPort("torque").Eval(receiver.GetMyContextFromRoot(simulator.get_context()))
    np.testing.assert_array_equal(applied, lcmt_panda_command.decode(node.last_command).joint_torque)
    reference = drake_anc.simulate(node.resolved)
    t, p = log.FindLog(simulator.get_context()).sample_times(), log.FindLog(simulator.get_context()).data()[:3].T
    p_diagram = np.column_stack([np.interp(t, reference.logs["t"], reference.logs["p"][:, i]) for i in range(3)])
    assert np.linalg.norm(p - p_diagram, axis=1).max() < 1e-3
