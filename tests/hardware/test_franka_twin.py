"""The in-diagram twin of a Franka run (``loop_measurement.franka_tracking``):
the station replays the driver's recorded delays (``CommandReplay``, from
the arm's telemetry by ``recorded_ages``), so that the diagram sees the
protocol's tick and every late or held answer the run had."""

import numpy as np

from franka_support import InProcess, panda_mocap

from drake_anc.cli.lcm_measure import franka_twin
from drake_anc.outputs.metrics import scored_position
from drake_anc.run import simulate
from drake_anc.scenario import load_scenario
from drake_anc.station.command_replay import recorded_ages


def test_the_twin_with_the_replayed_delays_follows_the_loop_closer_than_without():
    """Both sides in one process, one status in seven lost (the driver then
    holds the last answer: 2 ticks); the twin with those delays replayed
    is within 0.1 mm of the arm (measured 0.051 mm over 2 s) and within half
    of what the twin with the drive's tick alone is off (0.154 mm)."""
    duration = 1.5
    scenario = load_scenario(data=panda_mocap(duration))
    rig = InProcess(scenario, drop=lambda k: k % 7 == 5)
    rig.run(int(duration * 1000))
    tel = rig.side.telemetry.arrays()
    status, updates, applied = tel["status"], tel["updates"], tel["applied"]
    k0 = int(np.flatnonzero(status[:, 0] == applied[0, 0])[0])
    ages, damping = recorded_ages(status[:, 0], updates[:, 4], updates[:, 3] > 0)
    ages = ages[k0:]
    assert np.sum(ages == 2) > 150 and np.sum(ages == 1) > 1000 and ages.max() == 2
    assert damping[k0 + 1:].sum() == 0  # every tick after the first answer applied one
    t_log, p_log = rig.tool_positions()
    twin = franka_twin(scenario, 1000.0, 1)
    off = {}
    for name, replayed in (("replay", ages), ("plain", None)):
        ref = simulate(twin, command_ages=replayed)
        t = t_log - k0 * 1e-3
        keep = (t >= 0.0) & (t <= ref.logs["t"][-1])
        p_ref = scored_position(ref.logs)
        p_twin = np.column_stack([np.interp(t[keep], ref.logs["t"], p_ref[:, i]) for i in range(3)])
        off[name] = np.linalg.norm(p_log[keep] - p_twin, axis=1).max()
    assert off["replay"] < 1e-4 and off["replay"] < 0.5 * off["plain"], off
