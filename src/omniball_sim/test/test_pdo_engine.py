"""PdoEngine on its own.

Channels from the PDO records, RPDO reception and its deadline, TPDOs on SYNC and on the event
timer, with canopen's node on a virtual bus and a clock passed by hand. Times are binary
fractions where a test probes a deadline exactly.
"""

from __future__ import annotations

import struct
from collections import Counter

import pytest

from omniball_sim.firmware.pdo_engine import PdoEngine, read_channel

RPDO1, RPDO2, RPDO3 = 0x201, 0x301, 0x401
TPDO1, TPDO2 = 0x181, 0x281
RPDO_TIMEOUT = 0x8250


def setpoint(controlword: int = 0x0F, velocity: int = 1000) -> bytes:
    """RPDO1 as the generic EDS maps it: controlword (16 bits), target velocity (32)."""
    return struct.pack('<Hi', controlword, velocity)


class Engine:
    """A PdoEngine on booted generic objects, recording what it reports."""

    def __init__(self, objects, bus) -> None:
        self.objects = objects
        self.rejected: Counter[str] = Counter()
        self.lost: list[int] = []
        self.heard: list[int] = []
        self.acted: list[set[int]] = []
        self.pdos = PdoEngine(objects, bus.network, self.rejected,
                              master_lost=self.lost.append, master_heard=self.heard.append,
                              act_on_written=lambda: self.acted.append(objects.take_written()))
        self.pdos.configure()

    def write(self, index: int, subindex: int, fmt: str, value: int) -> None:
        """Store a PDO parameter as an SDO download would, then configure."""
        self.objects.store(index, subindex, struct.pack('<' + fmt, value))
        self.objects.take_written()
        self.pdos.configure()

    def enter(self, state: str) -> None:
        self.objects.node.nmt.state = state


@pytest.fixture
def engine(make_objects, bus):
    return Engine(make_objects(nmt_state='OPERATIONAL'), bus)


def test_configure_succeeds_with_the_channels_of_the_records(engine):
    # RPDO1, RPDO2 valid; RPDO3, RPDO4 with COB-ID bit 31 (invalid) in the generic EDS.
    assert engine.pdos.rpdo_ids == {RPDO1, RPDO2}
    assert engine.pdos.sync_cob_id == 0x080
    channel = read_channel(engine.objects, 1, 0x1400, 0x1600)
    assert (channel.cob_id, channel.transmission_type, channel.event_timer) == (RPDO1, 255,
                                                                                0.25)
    assert channel.entries == [(0x6040, 0, 2), (0x60FF, 0, 4)] and channel.length == 6
    assert not channel.synchronous


def test_rpdo_succeeds_applied_on_reception_for_type_255(engine):
    engine.pdos.on_rpdo(RPDO1, setpoint(0x0F, -2000), 1.0)
    assert engine.objects.value(0x60FF) == -2000
    assert engine.acted == [{0x6040, 0x60FF}]


def test_rpdo_succeeds_applied_on_the_next_sync_for_a_synchronous_type(engine):
    engine.write(0x1400, 2, 'B', 1)
    engine.pdos.on_rpdo(RPDO1, setpoint(0x0F, 3000), 1.0)
    assert engine.objects.value(0x60FF) == 0 and engine.acted == []
    engine.pdos.on_sync(b'', 1.01)
    assert engine.objects.value(0x60FF) == 3000 and engine.acted == [{0x6040, 0x60FF}]


def test_rpdo_fails_counted_with_a_wrong_length(engine):
    engine.pdos.on_rpdo(RPDO1, setpoint()[:5], 1.0)
    engine.pdos.service(10.0)
    assert engine.rejected == {'wrong length': 1}
    assert engine.acted == [] and engine.lost == []        # not stored, not armed


def test_rpdo_fails_counted_where_a_value_is_refused(engine):
    engine.write(0x1402, 1, 'I', RPDO3)                    # RPDO3 valid: 0x6040, 0x6060
    engine.pdos.on_rpdo(RPDO3, struct.pack('<Hb', 0x06, 1), 1.0)   # mode 1: refused
    assert engine.rejected == {'invalid content': 1}
    assert engine.acted == [{0x6040}]                     # what came before it is taken


def test_rpdo_fails_silently_outside_operational(engine):
    engine.enter('PRE-OPERATIONAL')
    engine.pdos.on_rpdo(RPDO1, setpoint(), 1.0)
    engine.enter('OPERATIONAL')
    engine.pdos.service(100.0)
    assert engine.acted == [] and engine.lost == []        # not applied, not armed


def test_rpdo_deadline_succeeds_fired_after_250_ms_of_silence_not_before(engine):
    engine.pdos.service(100.0)
    assert engine.lost == []                               # no RPDO yet: not armed
    engine.pdos.on_rpdo(RPDO1, setpoint(), 10.0)           # the first RPDO arms it
    engine.pdos.service(10.25)                             # exactly 250 ms: not missed
    assert engine.lost == []
    engine.pdos.service(10.251)
    engine.pdos.service(11.0)
    assert engine.lost == [RPDO_TIMEOUT]                   # once
    engine.pdos.on_rpdo(RPDO1, setpoint(), 11.0)
    assert engine.heard == [RPDO_TIMEOUT]


def test_rpdo_deadline_succeeds_forgotten_by_a_boot(engine):
    # Armed, then the drive boots (power, reset node or communication) with the same
    # configuration: its next OPERATIONAL waits for an RPDO again before any deadline.
    engine.pdos.on_rpdo(RPDO1, setpoint(), 10.0)
    engine.pdos.configure(fresh=True)
    engine.pdos.service(20.0)
    assert engine.lost == []
    engine.pdos.on_rpdo(RPDO1, setpoint(), 20.0)            # armed anew by the first RPDO
    engine.pdos.service(20.251)
    assert engine.lost == [RPDO_TIMEOUT]


def test_rpdo_deadline_succeeds_restarted_by_sync(engine):
    engine.pdos.on_rpdo(RPDO1, setpoint(), 10.0)
    engine.pdos.on_sync(b'', 10.125)
    engine.pdos.service(10.375)                            # 250 ms after the SYNC
    assert engine.lost == []
    engine.pdos.service(10.376)
    assert engine.lost == [RPDO_TIMEOUT]


def test_rpdo_deadline_succeeds_discounting_unobserved_time(engine):
    engine.pdos.on_rpdo(RPDO1, setpoint(), 10.0)
    engine.pdos.skip_unobserved(1.0, 11.125)               # stalled: heard as if at 11.0
    engine.pdos.service(11.25)
    assert engine.lost == []
    engine.pdos.service(11.251)
    assert engine.lost == [RPDO_TIMEOUT]


def test_disarm_succeeds_until_the_rpdo_comes_again(engine):
    engine.write(0x1400, 2, 'B', 1)
    engine.pdos.on_rpdo(RPDO1, setpoint(0x0F, 3000), 10.0)
    engine.pdos.disarm()                                   # the node left OPERATIONAL
    engine.pdos.on_sync(b'', 10.01)
    engine.pdos.service(20.0)
    assert engine.acted == [] and engine.lost == []        # dropped, and disarmed


def test_tpdo_succeeds_on_every_4th_sync_for_type_4(engine, bus):
    engine.write(0x1800, 2, 'B', 4)
    bus.sent()
    sent_on = []
    for sync in range(1, 9):
        engine.pdos.on_sync(b'', sync * 0.01)
        sent_on += [sync for can_id, _ in bus.sent() if can_id == TPDO1]
    assert sent_on == [4, 8]


def test_tpdo_succeeds_on_sync_only_when_changed_for_type_0(engine, bus):
    engine.write(0x1801, 2, 'B', 0)                        # TPDO2: 0x6064, 0x6077
    engine.write(0x1800, 1, 'I', 0x80000000 | TPDO1)      # TPDO1 off, out of the way
    for sync in range(3):
        engine.pdos.on_sync(b'', sync * 0.01)
    engine.objects.store(0x6064, 0, struct.pack('<i', 7))
    engine.pdos.on_sync(b'', 0.03)
    assert bus.sent() == [(TPDO2, struct.pack('<ih', 0, 0)), (TPDO2, struct.pack('<ih', 7, 0))]


def test_tpdo_succeeds_on_its_event_timer_for_type_254(engine, bus):
    engine.write(0x1800, 2, 'B', 254)
    engine.write(0x1800, 5, 'H', 125)                      # every 125 ms
    bus.sent()
    sent_at = []
    for now in (100.0, 100.0625, 100.125, 100.1875, 100.25):
        engine.pdos.service(now)
        sent_at += [now for can_id, _ in bus.sent() if can_id == TPDO1]
    assert sent_at == [100.0, 100.125, 100.25]
    engine.pdos.on_sync(b'', 100.3)
    assert [can_id for can_id, _ in bus.sent()] == [TPDO2]   # type 254 ignores SYNC


def test_sync_fails_silently_too_long_or_outside_operational(engine, bus):
    engine.pdos.on_sync(b'\x01\x02', 0.01)                 # a SYNC carries at most 1 byte
    engine.enter('PRE-OPERATIONAL')
    engine.pdos.on_sync(b'\x01', 0.02)
    assert bus.sent() == []
    engine.enter('OPERATIONAL')
    engine.pdos.on_sync(b'\x01', 0.03)                     # a counter byte is fine
    assert [can_id for can_id, _ in bus.sent()] == [TPDO1, TPDO2]


def test_configure_succeeds_keeping_an_unchanged_channel_armed(engine):
    engine.pdos.on_rpdo(RPDO1, setpoint(), 10.0)
    engine.write(0x1801, 2, 'B', 3)                        # another PDO changes
    engine.pdos.service(10.5)
    assert engine.lost == [RPDO_TIMEOUT]                   # RPDO1's deadline ran on
    engine.write(0x1005, 0, 'I', 0x081)
    assert engine.pdos.sync_cob_id == 0x081
