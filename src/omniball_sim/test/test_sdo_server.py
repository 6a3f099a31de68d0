"""SdoServer on its own.

Which requests reach canopen's SDO server, and the aborts and counts of the rest, on a virtual
bus.
"""

from __future__ import annotations

import struct
from collections import Counter

import pytest

from omniball_sim.firmware.sdo_server import SdoServer

SDO_TX = 0x580 + 1


def upload(index: int, subindex: int = 0) -> bytes:
    """Return an SDO initiate upload request (CiA 301)."""
    return struct.pack('<BHB4x', 0x40, index, subindex)


def download(index: int, subindex: int, data: bytes) -> bytes:
    """Return an expedited SDO initiate download request with its size."""
    return struct.pack('<BHB', 0x23 | (4 - len(data)) << 2, index, subindex) + \
        data.ljust(4, b'\x00')


def abort(index: int, subindex: int, code: int) -> tuple[int, bytes]:
    return SDO_TX, struct.pack('<BHBL', 0x80, index, subindex, code)


class Server:
    """An SdoServer on booted generic objects, recording what it let through."""

    def __init__(self, objects, bus) -> None:
        self.objects = objects
        self.rejected: Counter[str] = Counter()
        self.served: list[int] = []
        self.sdo = SdoServer(objects, bus.network, self.rejected,
                             before_serving=self.served.append)


@pytest.fixture
def server(make_objects, bus):
    return Server(make_objects(nmt_state='PRE-OPERATIONAL'), bus)


def test_upload_succeeds_through_canopen(server, bus):
    server.sdo.on_request(upload(0x1000))
    # Expedited upload response, 4 bytes (0x43): device type 0x00020192.
    assert bus.sent() == [(SDO_TX, b'\x43\x00\x10\x00\x92\x01\x02\x00')]
    assert server.served == [0x1000] and server.sdo.rx_cob_id == 0x601


def test_download_succeeds_leaving_the_written_object_to_act_on(server, bus):
    server.sdo.on_request(download(0x6085, 0, struct.pack('<I', 1000)))
    assert bus.sent() == [(SDO_TX, b'\x60\x85\x60\x00\x00\x00\x00\x00')]
    assert server.objects.take_written() == {0x6085}


def test_request_fails_silently_with_a_wrong_length(server, bus):
    server.sdo.on_request(upload(0x1000)[:7])
    assert bus.sent() == [] and server.rejected == {'wrong length': 1}


def test_request_fails_with_an_abort_for_an_unknown_command(server, bus):
    server.sdo.on_request(b'\xe0\x00\x10\x00\x00\x00\x00\x00')   # specifier 7: none
    assert bus.sent() == [abort(0x1000, 0, 0x05040001)]
    assert server.rejected == {'invalid content': 1} and server.served == []


def test_download_fails_with_the_abort_of_the_rules(server, bus):
    server.sdo.on_request(download(0x1000, 0, b'\x01\x00\x00\x00'))   # device type: ro
    assert bus.sent() == [abort(0x1000, 0, 0x06010002)]
    assert server.rejected == {} and server.served == []


def test_segment_fails_with_a_general_error_without_a_transfer(server, bus):
    server.sdo.on_request(b'\x60' + b'\x00' * 7)   # upload segment, no upload open
    assert bus.sent() == [abort(0x0000, 0, 0x08000000)]
    assert server.rejected == {'invalid content': 1}


def test_request_fails_silently_while_stopped(server, bus):
    server.objects.node.nmt.state = 'STOPPED'
    server.sdo.on_request(upload(0x1000))
    assert bus.sent() == [] and server.rejected == {}
