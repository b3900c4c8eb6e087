"""Driving a robot over LCM: the fixed-rate controller in one process, the
(simulated) arm in another, on Drake's Panda driver messages
(:mod:`.messages`), on this project's protocol (:mod:`.robot_side`,
:mod:`.controller_side`) or drake-franka-driver's (:mod:`.franka_driver`,
:mod:`.franka_controller`); the motion capture (:mod:`.mocap`), the streamed
targets (:mod:`.target_stream`) and the loop's measurement
(:mod:`.loop_measurement`, :mod:`.floor`).  The library; the apps' command
lines are in ``drake_anc.cli``.

See docs/hardware.md, "The code" (a line per module)."""

from .messages import Channels  # noqa: F401
