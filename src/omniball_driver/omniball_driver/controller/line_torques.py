"""The torque offset of the line a drive really draws between two SYNCs.

In cyclic synchronous velocity a drive takes, at each SYNC, the newest target it has and
goes to it in a straight line over the SYNC period; the torque offset it takes at the same
SYNC should be that line's. dynamics_node computes, for each setpoint, the torque of the
line from the setpoint before it (``feedforward_torque``) and the torque that holds the
setpoint's speed (``feedforward_hold_torque``), both stamped with the setpoint's stamp.
Which line a SYNC starts is known only here: a setpoint later than its period leaves that
period holding the old target, and the next period then runs through two setpoints. A line
torque is the hold torque plus H Δw / T, linear in the speed step, so the torque of the
line from the target taken at the last SYNC to the one taken now is the new target's hold
torque plus, for each setpoint the line runs through, its line torque less its hold torque.
For a held target that is its hold torque; for one setpoint, its line torque as given.
Where a part is missing (no hold torques published, a feedforward not yet arrived, stamps
out of order) the caller falls back to the newest line torque, as before this rule
(doc/identify.md measured what the fallback costs when a setpoint is late).

A setpoint reaches the driver a little before its feedforward (dynamics_node answers it).
A SYNC between the two would take the new target with the last line's torque: up to a
third of a newton-metre off on the simulator's plant, in 3-7 % of the SYNCs of a loaded
machine (doc/identify.md). So while the feedforward comes (the target held has its hold
torque), :meth:`LineTorques.held_back` names the setpoint to command instead, the newest
whose line is known: the drive then holds, or goes part of the way, with the right torque.

A line through two setpoints is the planned motion only in its end points: for a period
the drive accelerates twice as hard as the command limiter allowed, and the velocity loop
answers the step whatever the torque (in lockstep with the excitation of ``make identify``,
one setpoint in ten a period late raised the velocity error with the plant's own model
from 0.00013 to 0.0048 rad/s). So the next SYNC takes the setpoint after the held one
(:meth:`LineTorques.due`), and the one after that waits a period: each period is one
setpoint's line, with its own torque, and the stream runs a period behind until a period
brings no new setpoint (the same experiment: 0.00013 rad/s). A setpoint waits one period
at most: where more have come, the SYNC runs through all but the newest.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

#: Setpoints remembered per drive: a line runs through a few at most (a late command
#: makes two); the rest only bounds the memory.
HISTORY = 8


@dataclass
class _Setpoint:
    stamp: int
    speed: float | None = None
    line: float | None = None
    hold: float | None = None


class LineTorques:
    """One drive's recent setpoints (by stamp [ns]) and the feedforward of each."""

    def __init__(self) -> None:
        self._setpoints: deque[_Setpoint] = deque(maxlen=HISTORY)

    def clear(self) -> None:
        """Forget every setpoint: no line can be composed until new ones come."""
        self._setpoints.clear()

    def setpoint(self, stamp: int | None, speed: float | None = None) -> None:
        """Note a velocity setpoint [rad/s] taken in, by its stamp (None: it had none).

        A setpoint without a stamp, or not after the last one, cannot be told apart from
        the ones before: the history restarts (with it, where it has a stamp).
        """
        if stamp is None or (self._setpoints and stamp <= self._setpoints[-1].stamp):
            self.clear()
        if stamp is not None:
            self._setpoints.append(_Setpoint(stamp, speed))

    def torque(self, stamp: int | None, line: float | None = None,
               hold: float | None = None) -> None:
        """Note the line or hold torque [N·m] of the setpoint of ``stamp``.

        A torque of no setpoint remembered (none, or a stamp it never had: the zero of a
        refusal or of dynamics_node's shutdown) is the newest word on the torque: the
        history restarts, so that the torque goes out as it came.
        """
        for setpoint in self._setpoints:
            if stamp is not None and setpoint.stamp == stamp:
                if line is not None:
                    setpoint.line = line
                if hold is not None:
                    setpoint.hold = hold
                return
        self.clear()

    def offset(self, start: int | None, end: int | None) -> float | None:
        """Return the torque [N·m] of the line from setpoint ``start`` to setpoint ``end``.

        ``start`` is the target taken at the last SYNC, ``end`` the one the next SYNC takes;
        None where a part is unknown.
        """
        if start is None or end is None or start > end:
            return None
        stamps = [setpoint.stamp for setpoint in self._setpoints]
        if start not in stamps or end not in stamps:
            return None
        target = self._setpoints[stamps.index(end)]
        if target.hold is None:
            return None
        passed = [setpoint for setpoint in self._setpoints if start < setpoint.stamp <= end]
        if any(setpoint.line is None or setpoint.hold is None for setpoint in passed):
            return None
        return target.hold + sum(setpoint.line - setpoint.hold for setpoint in passed)

    def due(self, start: int | None, end: int | None) -> tuple[int, float] | None:
        """Return (stamp, speed) of the setpoint the next SYNC takes instead of ``end``.

        None: ``end`` itself. One setpoint a SYNC: where two came since ``start`` (one
        late for its SYNC), the older, and the newer waits for the SYNC after; where more
        came, the one before the newest, so none waits longer than a period.
        """
        if start is None or end is None:
            return None
        stamps = [setpoint.stamp for setpoint in self._setpoints]
        if start not in stamps or end not in stamps:
            return None
        since = [setpoint for setpoint in self._setpoints if start < setpoint.stamp <= end]
        if len(since) < 2 or since[-2].speed is None:
            return None
        return since[-2].stamp, since[-2].speed

    def held_back(self, start: int | None, end: int | None) -> tuple[int, float] | None:
        """Return (stamp, speed) of the setpoint to command instead of ``end`` for now.

        None: command ``end``, as the torque of its line from ``start`` is known, or no
        feedforward comes for the target ``start`` (its hold torque is unknown) and none
        is waited for. Otherwise the newest setpoint from ``start`` on, and before ``end``,
        whose line from ``start`` is known (at least ``start`` itself, which holds).
        """
        if self.offset(start, end) is not None or self.offset(start, start) is None:
            return None
        stamps = [setpoint.stamp for setpoint in self._setpoints]
        if end not in stamps:
            return None
        for setpoint in reversed(self._setpoints):
            if start <= setpoint.stamp < end and setpoint.speed is not None \
                    and self.offset(start, setpoint.stamp) is not None:
                return setpoint.stamp, setpoint.speed
        return None
