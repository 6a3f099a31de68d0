"""How close the driver's CAN log times are to bus times (the latency method's check).

In one process: the embedded simulator, the real DriveController on its virtual channel
with ``can_log_file`` set, and a tap: one more bus on the same channel. python-can's
virtual bus stamps a frame when ``send`` is called and hands that stamp to every other
bus on the channel, so the tap sees each frame the driver sends with its bus time. Each
transmitted frame of the log is paired with the tap's copy (:func:`log_offsets`); the
difference is the error of taking a frame's time from the log.
"""

from __future__ import annotations

import bisect
import time
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import can

from omniball_driver.bus.embedded_simulator import EmbeddedSimulator
from omniball_driver.controller.drive_controller import DriveController
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.drive.units import DriveUnits
from omniball_sim.physics.simulator_records import SimulatorConfig

from benchmarks import stats
from benchmarks.can_log import Frame, read_frames
from benchmarks.ros_probe import wait_until

SETPOINT_RATE = 50.0
#: The log keeps times to the microsecond (candump format), rounded: a bus copy up to that
#: much after a frame's logged time can still be the frame's own [s].
LOG_RESOLUTION = 1e-6


def run(seconds: float, workdir: Path) -> dict[str, object]:
    log = workdir / 'log-vs-bus.log'
    simulator = EmbeddedSimulator((1, 2), SimulatorConfig())
    simulator.start()
    tap = can.Bus(interface='virtual', channel=simulator.channel, receive_own_messages=False)
    settings = ControllerSettings(units=DriveUnits(), can_log_file=str(log),
                                  can_channel=simulator.channel)
    controller = DriveController(simulator.open_bus(), simulator.open_bus, settings)
    tapped: list[can.Message] = []
    try:
        controller.start()
        wait_until(lambda: controller.status().enabled, 30.0, 'the drives to be enabled')
        end = time.monotonic() + seconds
        speed = 5.0
        while time.monotonic() < end:
            speed = 11.0 - speed                       # 5, 6, 5, 6 … rad/s
            controller.set_velocity_setpoints([speed, speed])
            time.sleep(1.0 / SETPOINT_RATE)
    finally:
        controller.stop()
        while (msg := tap.recv(timeout=0.0)) is not None:
            tapped.append(msg)
        tap.shutdown()
        simulator.stop()
    sent = [f for f in read_frames(log) if f.transmitted]
    offsets_us = [1e6 * offset for offset in log_offsets(sent, tapped)]
    return {'offset_us': stats.summary(offsets_us), 'frames_matched': len(offsets_us),
            'frames_logged': len(sent)}


def log_offsets(sent: Sequence[Frame], tapped: Sequence[can.Message]) -> list[float]:
    """Return logged time − bus time [s] of each logged frame whose copy is on the bus.

    A frame's copy is the last frame of its id and bytes that the bus carried by the
    frame's logged time, unless a frame logged before it took that one. The driver stamps a
    frame after the bus took it (``ObservedNetwork._send``), on the clock the virtual bus
    stamps with, so its copy is never later than its stamp, however late the stamp. And
    the next identical frame is never earlier than the stamp: one thread at a time sends
    each id and bytes (PDOs and SYNC under the control loop's send lock, which the logging
    is inside of), and it sends nothing while it has yet to stamp. Were two threads to
    send the same bytes at once, one of the two would be left out, not paired far off.

    Frames of other ids or bytes play no part, so the order the log wrote them in does not
    matter. An in-order match over all frames would go wrong on one logged out of bus
    order (two sending threads; at start-up the supervisor's SDOs beside the control loop):
    it paired the frames after it with identical ones sent later, here up to 40 ms later,
    where the RPDO1 bytes of 5 and 6 rad/s come round again.
    """
    copies: dict[tuple[int, bytes], list[float]] = defaultdict(list)
    for msg in tapped:
        copies[msg.arbitration_id, bytes(msg.data)].append(msg.timestamp)
    # Per id and bytes, the first copy that no frame logged so far could have taken.
    untaken: dict[tuple[int, bytes], int] = defaultdict(int)
    offsets = []
    for frame in sent:
        key = frame.can_id, frame.data
        times, start = copies[key], untaken[key]
        # The virtual bus stamps under the driver's send lock: each list is in time order.
        end = bisect.bisect_right(times, frame.timestamp + LOG_RESOLUTION, lo=start)
        if end > start:
            offsets.append(frame.timestamp - times[end - 1])
        untaken[key] = end
    return offsets
