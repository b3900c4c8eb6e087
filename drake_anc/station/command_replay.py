"""A driver's recorded command delays replayed in the diagram: at each tick
the command of the sample the real loop's applied command answered
(docs/hardware.md, "The twin")."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

#: Ticks of commands kept: an older one the driver would have expired (0.1 s).
REPLAY_DEPTH = 128


class CommandReplay(LeafSystem):
    """At tick ``k`` (``t_k = k h``) the output is the input of sample ``k -
    ages[k]``: the command the driver applied at its tick ``k`` answered its
    status ``k - ages[k]`` (1: the protocol's own tick; 2 or more: answers
    late, or held), so that the arm behind it sees the recorded sequence of
    delays with this diagram's own commands.  Beyond the recording the age is
    1.  Before the first sample the output is 0.

    .. pydrake_system::

        name: CommandReplay
        input_ports:
        - command
        output_ports:
        - delayed_command

    State: the last :data:`REPLAY_DEPTH` samples of the input, each in the
    slot of its index modulo the depth, pushed by the periodic update at
    every tick, and the newest index.  The output reads the slot of ``k -
    ages[k]`` (``ages`` clipped to ``[1, REPLAY_DEPTH - 1]``): the same value
    before and after that tick's push, so a consumer sampled at ``t_k`` (the
    drives) sees it whatever the order of the updates.

    Args:
        size: the command's size.
        period: the tick ``h`` (s).
        ages: ticks between each tick and the sample its command answered
            (integers >= 1, from tick 0).
    """

    def __init__(self, size: int, period: float, ages):
        super().__init__()
        ages = np.asarray(ages, dtype=float)
        if ages.ndim != 1 or not np.all(np.isfinite(ages)) or np.any(ages < 1):
            raise ValueError("ages: whole numbers of ticks >= 1, one per tick")
        self.size, self.period = int(size), float(period)
        self.ages = np.clip(np.round(ages).astype(int), 1, REPLAY_DEPTH - 1)
        self._buffer = self.DeclareDiscreteState(BasicVector(np.zeros(REPLAY_DEPTH * self.size)))
        self._newest = self.DeclareDiscreteState(BasicVector([-1.0]))
        self._command = self.DeclareVectorInputPort("command", self.size)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._push)
        self.DeclareVectorOutputPort("delayed_command", self.size, self._calc,
                                     prerequisites_of_calc={self.time_ticket(), self.xd_ticket()})

    def tick(self, t: float) -> int:
        return int(np.floor(t / self.period + 1e-6))

    def age(self, k: int) -> int:
        return int(self.ages[k]) if 0 <= k < self.ages.size else 1

    def _push(self, context, discrete_state):
        k = self.tick(context.get_time())
        slot = (k % REPLAY_DEPTH) * self.size
        buffer = discrete_state.get_mutable_vector(self._buffer).get_mutable_value()
        buffer[slot:slot + self.size] = self._command.Eval(context)
        discrete_state.get_mutable_vector(self._newest).SetAtIndex(0, float(k))

    def _calc(self, context, output):
        k = self.tick(context.get_time())
        j = k - self.age(k)
        if j < 0 or j > context.get_discrete_state(self._newest).GetAtIndex(0):
            output.SetFromVector(np.zeros(self.size))
            return
        slot = (j % REPLAY_DEPTH) * self.size
        output.SetFromVector(context.get_discrete_state(self._buffer).get_value()[slot:slot + self.size])


def recorded_ages(status_utimes, applied_utimes, commanded):
    """``(ages, damping)`` per tick from a Franka run's telemetry: tick ``k``'s
    status ``utime`` (``status_utimes[k]``), the ``utime`` of the command it
    held (``applied_utimes[k]``: the status that command answered) and
    whether it applied one (``commanded[k]``; False: the driver's damping,
    before the first command or after one expired).  A tick in damping takes
    the age of a hold of the last command applied (``damping`` marks them:
    the diagram cannot replay the driver's damping)."""
    status_utimes = np.asarray(status_utimes)
    index = {int(u): k for k, u in enumerate(status_utimes)}
    n = len(applied_utimes)
    ages = np.ones(n, dtype=int)
    damping = np.zeros(n, dtype=bool)
    last = None  # the status index of the last command applied
    for k in range(n):
        j = index.get(int(applied_utimes[k])) if commanded[k] else None
        if j is not None and j < k:
            last = j
        else:
            damping[k] = True
        ages[k] = k - last if last is not None else 1
    return ages, damping
