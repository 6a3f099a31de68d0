"""How close the driver's CAN log times are to bus times (the latency method's check).

In one process: the embedded simulator, the real DriveController on its virtual channel
with ``can_log_file`` set, and a tap: one more bus on the same channel. python-can's
virtual bus stamps a frame when ``send`` is called and hands that stamp to every other
bus on the channel, so the tap sees each frame the driver sends with its bus time. Each
transmitted frame of the log is matched to the tap's copy (same id and data, in order);
the difference is the error of taking a frame's time from the log.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from omniball_driver.bus.embedded_simulator import EmbeddedSimulator
from omniball_driver.controller.drive_controller import DriveController
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.drive.units import DriveUnits
from omniball_sim.physics.simulator_records import SimulatorConfig

from benchmarks import stats
from benchmarks.can_log import read_frames
from benchmarks.ros_probe import wait_until

SETPOINT_RATE = 50.0
#: How far after its logged time a frame's copy on the tap is looked for [s].
MATCH_WINDOW = 0.05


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
    # The driver's frames as the tap saw them, in order (no drive sends on the driver's ids).
    driver_ids = {f.can_id for f in sent}
    on_bus = [m for m in tapped if m.arbitration_id in driver_ids]
    offsets_us, cursor = [], 0
    for frame in sent:
        # Only as far as MATCH_WINDOW past the logged time: a frame logged out of bus order
        # (two sending threads) must not match an identical frame (a SYNC, a repeated RPDO)
        # much later, which would skip every frame in between.
        for index in range(cursor, len(on_bus)):
            msg = on_bus[index]
            if msg.timestamp > frame.timestamp + MATCH_WINDOW:
                break
            if msg.arbitration_id == frame.can_id and bytes(msg.data) == frame.data:
                offsets_us.append(1e6 * (frame.timestamp - msg.timestamp))
                cursor = index + 1
                break
    return {'offset_us': stats.summary(offsets_us), 'frames_matched': len(offsets_us),
            'frames_logged': len(sent)}
