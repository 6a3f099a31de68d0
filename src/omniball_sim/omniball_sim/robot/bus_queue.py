"""Whether frames wait on a bus for its reader: what may move the emulated drives' time on.

A frame is met at the time it was on the bus (:mod:`omniball_sim.robot.virtual_robot`), so
nothing may integrate the physics past a frame still waiting to be read: a SYNC then met
the drives already beyond it, and they sampled and started their line late by the gap, an
error of ẇ × that gap whatever the model. The readers of the truth (the IMU at 200 Hz, the
ground truth, fault injection) would otherwise do so whenever the drives' thread is slow
to read: under load, a SYNC waits 1-4 ms for it.
"""

from __future__ import annotations

import select

import can


def frames_waiting(bus: can.BusABC) -> bool:
    """Return whether a received frame waits to be read on ``bus``.

    python-can's virtual bus by its queue; one with a file descriptor (SocketCAN, the
    unix socket bus) by polling it. A bus with neither is taken as empty, as before.
    """
    queue = getattr(bus, 'queue', None)
    if queue is not None:
        return not queue.empty()
    try:
        fileno = bus.fileno()
    except (NotImplementedError, OSError, ValueError):
        return False
    return bool(select.select([fileno], [], [], 0)[0])
