"""``CommandReplay`` (a driver's recorded delays replayed in the diagram) and
``recorded_ages`` (the delays from a Franka run's telemetry)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_anc.station.command_replay import REPLAY_DEPTH, CommandReplay, recorded_ages

H = 1e-3


class TickSource(LeafSystem):
    """Outputs ``[k, -k]`` at ``t`` in ``[t_k, t_k+1)``."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("y", 2, lambda c, o: o.SetFromVector(
            np.floor(c.get_time() / H + 1e-6) * np.array([1.0, -1.0])))


def replayed(ages, ticks):
    """The replay's output sampled as a discrete consumer sees it (at each
    tick, before the updates of that tick) and after them."""
    builder = DiagramBuilder()
    source = builder.AddSystem(TickSource())
    replay = builder.AddSystem(CommandReplay(2, H, ages))
    builder.Connect(source.get_output_port(), replay.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    before, after = [], []
    for k in range(ticks):
        simulator.AdvanceTo(k * H)  # the updates of tick k not yet run
        sub = replay.GetMyContextFromRoot(context)
        before.append(replay.get_output_port().Eval(sub).copy())
        simulator.AdvanceTo((k + 0.5) * H)
        after.append(replay.get_output_port().Eval(sub).copy())
    return np.array(before), np.array(after)


def test_each_tick_outputs_the_sample_its_age_names_before_and_after_the_tick():
    ages = [1, 1, 1, 2, 3, 1, 4, 5, 1, 1]  # an answer late, a hold of it, on time, a hold again
    before, after = replayed(ages, 14)
    expected = [max(k - (ages[k] if k < len(ages) else 1), -1) for k in range(14)]  # -1: none yet (zeros)
    for k, j in enumerate(expected):
        want = np.zeros(2) if j < 0 else np.array([j, -j], dtype=float)
        np.testing.assert_array_equal(before[k], want, err_msg=f"tick {k}")
        np.testing.assert_array_equal(after[k], want, err_msg=f"tick {k}")


def test_ages_are_checked_and_clipped_to_the_buffer():
    with pytest.raises(ValueError, match="ages"):
        CommandReplay(2, H, [1, 0, 1])
    with pytest.raises(ValueError, match="ages"):
        CommandReplay(2, H, [1, np.nan])
    assert CommandReplay(2, H, [1, 10 * REPLAY_DEPTH]).age(1) == REPLAY_DEPTH - 1


def test_recorded_ages_from_the_drivers_telemetry():
    """Statuses at ticks 0..7 (their utimes), the command held at each tick
    (the utime of the status it answered) and whether one was applied."""
    status = 1000 + 17 * np.arange(8)
    held = [0, status[0], status[1], status[1], status[1], status[4], 0, status[6]]
    commanded = [False, True, True, True, True, True, False, True]
    ages, damping = recorded_ages(status, held, commanded)
    np.testing.assert_array_equal(ages, [1, 1, 1, 2, 3, 1, 2, 1])  # tick 6 damped: a hold of status 4's answer
    np.testing.assert_array_equal(damping, [True, False, False, False, False, False, True, False])
