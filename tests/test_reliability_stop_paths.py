"""The stop paths of issue 25.

Seven ways a motor kept turning when it should have stopped, or started when nobody asked, each
against the real DriveController and the emulated drives on a python-can virtual bus
(controller_rig.py), and one against driver_node.

Hand numbers (controller_rig's units): 4096 increments per motor turn × gear 4 = 2607.5946
increments per roller radian, so 10 rad/s is 0x60FF = 26 076 increments/s; the roller's
rated torque is 4 × 0.12 = 0.48 N·m, so 0.12 N·m is 0x60B2 = 250 ‰.
"""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import pytest
from controller_fakes import FakeNetwork, PolicyRig, make_operational
from controller_rig import Rig
from reliability_cases import bound
from support import FrameRecorder, wait_for

from omniball_common.cia402 import State, state_from_statusword
from omniball_driver.controller.bus_health import BusHealth
from omniball_driver.controller.control_loop import ControlLoop
from omniball_driver.controller.drive_table import UNWATCHED
from omniball_driver.controller.feedback_assembly import FeedbackAssembly
from omniball_driver.controller.status import LinkState
from omniball_driver.controller.watchdogs import Watchdogs
from omniball_driver.drive.units import INT32_MAX, DriveUnits
from omniball_sim.firmware.eds_files import eds_path

CRUISE = 10.0
#: The feedback sets a test watches for something that must not happen: 50 at the 100 Hz
#: control rate, half a second of the robot left alone.
QUIET_SETS = 50


class SetpointStream:
    """A live setpoint stream (what cmd_vel_node sends) at 50 Hz while in the ``with``."""

    def __init__(self, r: Rig, speeds: tuple[float, float]) -> None:
        self._r = r
        self.speeds = speeds
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='setpoint-stream')

    def _run(self) -> None:
        while not self._stop.is_set():
            self._r.controller.set_velocity_setpoints(list(self.speeds))
            self._stop.wait(0.02)

    def __enter__(self) -> SetpointStream:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._thread.join()


def statuswords(recorder: FrameRecorder, node_id: int, since: float) -> list[tuple[float, int]]:
    """(send stamp, statusword) of every TPDO1 of the drive sent from ``since`` on."""
    return [(sent, int.from_bytes(bytes(m.data[:2]), 'little'))
            for sent, m in recorder.sent(0x180 + node_id, since) if len(m.data) == 6]


def left_enabled(recorder: FrameRecorder, node_id: int, since: float) -> float | None:
    """When the drive first reported a state other than OPERATION ENABLED after ``since``."""
    for sent, word in statuswords(recorder, node_id, since):
        if state_from_statusword(word) is not State.OPERATION_ENABLED:
            return sent
    return None


def rpdo1(recorder: FrameRecorder, node_id: int, since: float) -> list[tuple[int, int]]:
    """(controlword, 0x60FF) of every RPDO1 the master sent the drive from ``since`` on."""
    return [(int.from_bytes(bytes(m.data[:2]), 'little'),
             int.from_bytes(bytes(m.data[2:6]), 'little', signed=True))
            for _, m in recorder.sent(0x200 + node_id, since) if len(m.data) == 6]


def quiet(r: Rig, sets: int = QUIET_SETS) -> None:
    """Let ``sets`` more feedback sets go by (the robot left alone meanwhile)."""
    seen = len(r.feedback)
    r.wait(lambda: len(r.feedback) >= seen + sets, f'{sets} more feedback sets')


def eds_without(tmp_path: Path, indices: tuple[int, ...]) -> str:
    """Return the generic drive's EDS less the objects ``indices``.

    Less their sections and entries in the object lists: a drive that lacks them, for the
    robot alone.
    """
    text = Path(eds_path('generic')).read_text()
    names = {f'{index:04X}' for index in indices}
    kept, skipping = [], False
    for line in text.splitlines():
        section = re.fullmatch(r'\[([0-9A-Fa-f]{4})(sub[0-9A-Fa-f]+)?\]', line.strip())
        if line.startswith('['):
            skipping = bool(section) and section.group(1).upper() in names
        entry = re.fullmatch(r'(\d+)=0x([0-9A-Fa-f]{4})', line.strip())
        if skipping or (entry and entry.group(2).upper() in names):
            continue
        kept.append(line)
    # Renumber each object list and its count, as an EDS must list them.
    out, number = [], 0
    for line in kept:
        entry = re.fullmatch(r'(\d+)=0x([0-9A-Fa-f]{4})', line.strip())
        if line.startswith('['):
            number = 0
        if entry:
            number += 1
            line = f'{number}=0x{entry.group(2)}'
        out.append(line)
    text = '\n'.join(out) + '\n'
    for section in ('MandatoryObjects', 'OptionalObjects', 'ManufacturerObjects'):
        block = re.search(rf'\[{section}\]\n(.*?)(?=\n\[|\Z)', text, re.S)
        if block:
            count = len(re.findall(r'^\d+=0x', block.group(1), re.M))
            text = text.replace(block.group(0), re.sub(r'SupportedObjects=\d+',
                                                       f'SupportedObjects={count}',
                                                       block.group(0)))
    path = tmp_path / 'unwatched_drive.eds'
    path.write_text(text)
    return str(path)


# -- hole 1: a drive that stops by itself -----------------------------------------------------
def test_drive_stopping_by_itself_fails_to_leave_the_other_turning_or_to_restart(
        rig, record_property):
    r = rig(record=True)
    r.enable()
    with SetpointStream(r, (CRUISE, CRUISE)):
        r.run((CRUISE, CRUISE), tolerance=0.2)
        pressed = time.monotonic()
        # Drive 1's quick-stop input: it quick-stops by itself, no fault, no EMCY.
        r.robot.set_quick_stop_input(1, True)
        wait_for(lambda: left_enabled(r.recorder, 2, pressed) is not None, 5.0,
                 'drive 2 leaving OPERATION ENABLED')
        stop = left_enabled(r.recorder, 2, pressed) - pressed
        assert stop <= bound('drive_stops_by_itself'), stop
        record_property('drive stopping by itself: other drive stopping [s]', round(stop, 3))
        status = r.controller.status()
        assert status.stop_reason.startswith('node 0x01 left OPERATION ENABLED by itself')
        assert not status.enable_requested
        # Held for the quiet time with the stream going on: neither drive enabled again.
        quiet(r)
        since = pressed + stop + 0.05
        for node_id in (1, 2):
            assert all(state_from_statusword(word) is not State.OPERATION_ENABLED
                       for _, word in statuswords(r.recorder, node_id, since)), node_id
        r.robot.set_quick_stop_input(1, False)
        released = time.monotonic()
        quiet(r)
        # Released: still stopped, until the operator asks.
        assert [r.robot.cia402_state(n) for n in (1, 2)] == [State.SWITCH_ON_DISABLED] * 2
        assert all(velocity == 0 for _, velocity in rpdo1(r.recorder, 1, released)
                   + rpdo1(r.recorder, 2, released))
        accepted, message = r.controller.request_enable(True)
        assert accepted, message
        r.wait(lambda: r.speed_near(0, CRUISE, 0.2) and r.speed_near(1, CRUISE, 0.2),
               'both rollers at the stream\'s speed again')


def test_auto_enable_fails_to_enable_while_the_drive_holds_its_input(rig):
    r = rig(auto_enable=True)
    r.wait(lambda: r.controller.status().enabled, 'enabled by auto_enable')
    with SetpointStream(r, (5.0, 5.0)):
        r.run((5.0, 5.0), tolerance=0.2)
        r.robot.set_quick_stop_input(1, True)
        r.wait(lambda: r.robot.cia402_state(2) is State.SWITCH_ON_DISABLED, 'drive 2 stopped')
        quiet(r)
        # The stop has run its course and setpoints come, but drive 1 refuses to power up:
        # drive 2 must not run alone (every command zero until both are enabled).
        assert r.robot.cia402_state(1) is State.SWITCH_ON_DISABLED
        assert r.motor_speed(1) == pytest.approx(0.0, abs=0.5)      # drive 2, axis 1
        r.robot.set_quick_stop_input(1, False)
        r.wait(lambda: r.speed_near(0, 5.0, 0.2) and r.speed_near(1, 5.0, 0.2),
               'both rollers running again once the input is released')


# -- hole 2: enabling past require_master_watch --------------------------------------------
@pytest.mark.parametrize('policy', ['enable_on_start', 'auto_enable'])
def test_unwatched_drive_fails_to_be_enabled_at_start_or_by_auto_enable(rig, tmp_path, policy):
    # Drive 1 has neither 0x1016 nor life guarding: it cannot notice a dead master.
    unwatched = eds_without(tmp_path, (0x1016, 0x100C, 0x100D))
    r = rig(drive_eds=[unwatched, 'generic'], **{policy: True})
    r.wait_operational()
    quiet(r)
    status = r.controller.status()
    assert status.drives[0].unwatched and not status.drives[1].unwatched
    assert not status.enabled
    assert [r.robot.cia402_state(n) for n in (1, 2)] == [State.SWITCH_ON_DISABLED] * 2
    accepted, message = r.controller.request_enable(True)
    assert not accepted and message == f'cannot enable: node 0x01 {UNWATCHED}'


# -- hole 3: master_timeout 0 without an RPDO deadline ---------------------------------------
def test_rpdo_deadline_fails_to_count_as_a_master_watch_when_the_drive_has_it_at_zero(rig):
    # The vendor drive powers up with 0x1400:05 = 0 ("not used"); master_timeout 0 leaves it.
    r = rig(drive_eds='vendor', master_timeout=0.0, enable_on_start=True)
    r.wait_operational()
    quiet(r)
    status = r.controller.status()
    assert all(drive.unwatched for drive in status.drives)
    assert dict(status.drives[0].features)['master watch'] == (
        'none: master_timeout is 0 and the RPDO deadline 0x1400:05 is 0 (not used)')
    assert not status.enabled
    assert [r.robot.cia402_state(n) for n in (1, 2)] == [State.SWITCH_ON_DISABLED] * 2


def test_rpdo_deadline_succeeds_as_the_master_watch_when_read_back(rig):
    # The generic drive's 0x1400:05 is 250 ms: read back, it is a watch, and it works.
    r = rig(record=True, master_timeout=0.0)
    r.enable()
    assert dict(r.controller.status().drives[0].features)['master watch'] == (
        'RPDO deadline only (master_timeout 0): 0x1400:05 = 250 ms')
    r.run((5.0, 5.0), tolerance=0.2)
    # The master dies: its bus goes away and is not reopened.
    r.reopen_allowed = False
    crashed = time.monotonic()
    for bus in r.driver_buses:
        bus.shutdown()
    for node_id in (1, 2):
        emcy = r.recorder.wait_for(0x80 + node_id, lambda m: m.data[:2] == b'\x50\x82',
                                   since=crashed, what='EMCY 0x8250 RPDO timeout')
        assert emcy is not None
    r.wait(lambda: abs(r.motor_speed(0)) < 1.0 and abs(r.motor_speed(1)) < 1.0,
           'both motors at rest')


# -- hole 4: setpoints older than the enable -------------------------------------------------
def test_setpoint_older_than_the_enable_fails_to_reach_the_drive(rig):
    r = rig(record=True)
    r.enable()
    r.run((5.0, 5.0), tolerance=0.2)
    r.robot.inject_fault(1, 0x2310)
    r.wait(lambda: r.drive_status(0).cia402_state == 'FAULT', 'drive 1 in FAULT')
    assert r.controller.reset_faults()[0]
    r.wait(lambda: all(r.drive_status(i).cia402_state == 'SWITCH ON DISABLED'
                       for i in (0, 1)), 'both disabled')
    # The last setpoint and torque came before the enable; none since.
    r.controller.set_velocity_setpoints([9.4, 9.4])
    r.controller.set_torque_offsets([0.12, 0.12])
    assert r.controller.request_enable(True)[0]
    enabled = time.monotonic()
    r.wait(lambda: r.controller.status().enabled, 'both enabled')
    quiet(r)
    # Not one RPDO since the enable carried a velocity or a torque offset.
    for node_id in (1, 2):
        assert {velocity for _, velocity in rpdo1(r.recorder, node_id, enabled)} == {0}
        offsets = {int.from_bytes(bytes(m.data[:2]), 'little', signed=True)
                   for _, m in r.recorder.sent(0x300 + node_id, enabled)}
        assert offsets <= {0}, offsets
    assert all(abs(r.motor_speed(axis)) < 1.0 for axis in (0, 1))
    r.run((2.0, 2.0), tolerance=0.2)                  # a fresh one drives


# -- hole 6: a chronically late control loop -------------------------------------------------
def test_lost_drive_succeeds_being_found_on_time_under_a_late_control_loop(rig, caplog,
                                                                           record_property):
    # Every cycle starts 250 ms late (the control thread kept from a core) while the bus
    # thread and the drives run: the drives watch the master for 1 s so that they do not
    # stop for that, and the driver watches them with the default heartbeat_timeout 0.35 s.
    r = rig(master_timeout=1.0)
    r.enable()
    loop = r.controller._loop
    cycle = loop.cycle

    def late_cycle(now: float) -> None:
        time.sleep(0.25)
        cycle(time.monotonic())
    loop.cycle = late_cycle
    try:
        quiet(r, 8)                                    # the late cycles have begun
        lost = time.monotonic()
        r.robot.power_off(2)
        r.wait(lambda: r.drive_status(1).link is LinkState.LOST, 'drive 2 lost', 5.0)
        found = time.monotonic() - lost
    finally:
        loop.cycle = cycle
    # heartbeat_timeout 0.35 s + one late cycle 0.26 s + the margin; the old excuse of each
    # late cycle took about 1.5 s.
    assert found <= bound('late_control_loop'), found
    record_property('late control loop: drive lost after [s]', round(found, 3))
    silence = float(re.search(r'node 0x02 lost: no heartbeat for ([0-9.]+) s',
                              caplog.text).group(1))
    assert silence >= 0.35                             # the silence as it was, not excused


# -- hole 7: the INTEGER32 range ---------------------------------------------------------------
def test_setpoints_beyond_the_drive_range_succeed_scaled_together_keeping_the_direction():
    # A 20-bit encoder and a 100:1 gear: 2^20 × 100 / 2π = 16 688 814 increments per roller
    # radian, so INTEGER32 ends at 2 147 483 647 / 16 688 814 = 128.68 rad/s.
    units = DriveUnits(encoder_increments_per_rev=2 ** 20, gear_ratio=100.0, rated_torque=0.12)
    parts = PolicyRig(units=units)
    network = FakeNetwork(parts.journal)
    policy = parts.policy
    loop = ControlLoop(parts.table, parts.settings, network, policy,
                       Watchdogs(parts.table, parts.settings, policy),
                       FeedbackAssembly(parts.table, policy),
                       BusHealth(parts.table, parts.settings, policy))
    for drive in parts.table.drives:
        make_operational(drive, 1.0, State.OPERATION_ENABLED)
    policy.enable_wanted = True
    loop.set_setpoints([140.0, 70.0], torque=False, now=1.0)
    loop.cycle(1.01)
    sent = {entry[1]: entry[2][1] for entry in parts.journal if entry[0] == 'RPDO'}
    # 140 rad/s is 2.3364e9 increments/s: both scaled by 2 147 483 647 / 2.3364e9 = 0.9191,
    # so (128.68, 64.34) rad/s; the ratio 2 : 1 (the direction of travel) kept.
    assert sent[1] == INT32_MAX
    assert sent[2] == pytest.approx(INT32_MAX / 2, abs=1)
    assert sent[1] / sent[2] == pytest.approx(2.0, rel=1e-8)


# -- also: a lost drive still gets a stop ---------------------------------------------------
def test_lost_drive_succeeds_being_sent_a_quick_stop_and_zero_while_sync_goes_on(rig):
    r = rig(record=True)
    r.enable()
    r.run((5.0, 5.0), tolerance=0.2)
    powered_off = time.monotonic()
    r.robot.power_off(2)
    r.wait(lambda: r.drive_status(1).link is LinkState.LOST, 'drive 2 lost')
    # Once lost, until the supervisor tries it again (back-off 0.2 s), each cycle sends it
    # RPDO1 with quick stop (0x02) and zero velocity instead of its setpoint (0x0F, 5 rad/s
    # = 13 038 increments/s); then nothing while it is being configured.
    r.recorder.wait_for(0x202, lambda m: len(m.data) == 6 and m.data[:2] == b'\x02\x00',
                        since=powered_off, what='RPDO1 quick stop to the lost drive')
    frames = rpdo1(r.recorder, 2, powered_off)
    first_stop = frames.index((0x02, 0))
    assert set(frames[:first_stop]) == {(0x0F, 13038)}, frames
    assert set(frames[first_stop:]) == {(0x02, 0)}, frames
