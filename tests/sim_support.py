"""A CANopen master beside the emulated drives, for the test_sim_* tests.

The master is canopen's own RemoteNode on a second python-can ``virtual`` bus of the same
channel (in-process), with the drive's shipped EDS; a recorder (support.FrameRecorder)
keeps every frame the drives send so that tests can wait for the one they expect.
"""

from __future__ import annotations

import struct
import time
import uuid
from dataclasses import dataclass

import can
import canopen
from support import FrameRecorder

from omniball_common.cia402 import State, state_from_statusword
from omniball_sim.firmware.eds_files import eds_path
from omniball_sim.robot.virtual_robot import VirtualRobot

SYNC_PERIOD = 0.01
ENABLE_SEQUENCE = (0x06, 0x07, 0x0F)
#: Bound of every wait for a frame or state [s]: it costs nothing when the frame comes.
TIMEOUT = 10.0
#: The master's wait for each SDO answer [s], one try: the virtual bus loses nothing, and a
#: second request after a late answer would pair the late answer with the wrong request.
SDO_TIMEOUT = 5.0
#: RPDO deadline (0x1400:05) the rigs give their drives instead of the EDS's 250 ms, and
#: the heartbeat consumer time of the tests that watch a master heartbeat [ms]. The master
#: shares the test process with the drives: on a loaded 2-core machine a drive went 0.82 s
#: without handling a SYNC it had been sent, a master loss that never was; 2 s is over 2x.
MASTER_TIMEOUT_MS = 2000


@dataclass
class Rig:
    """Robot under test, master network and node handles, the frame recorder."""

    robot: VirtualRobot
    network: canopen.Network
    nodes: dict[int, canopen.RemoteNode]
    frames: FrameRecorder
    channel: str
    robot_bus: can.BusABC
    sync_running: bool = False

    def master_bus(self) -> can.BusABC:
        return self.network.bus

    def start_sync(self, period: float = SYNC_PERIOD) -> None:
        """Start the master's SYNC producer, once."""
        if not self.sync_running:
            self.network.sync.start(period)
            self.sync_running = True

    def close(self) -> None:
        self.robot.stop()
        if self.sync_running:
            self.network.sync.stop()
        self.network.disconnect()
        self.robot_bus.shutdown()


def make_rig(name: str, node_ids: tuple[int, int] = (1, 2), start: bool = True,
             **robot_options: object) -> Rig:
    """Return a robot and a master on a fresh virtual channel (unique per call).

    Started, its drives have the RPDO deadline ``MASTER_TIMEOUT_MS``.
    """
    channel = f'sim-{name}-{uuid.uuid4().hex[:8]}'
    robot_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    master_bus = can.Bus(interface='virtual', channel=channel, receive_own_messages=False)
    frames = FrameRecorder()
    network = canopen.Network(master_bus)
    network.NOTIFIER_CYCLE = 0.1  # stop() joins the reader within one cycle
    network.listeners.append(frames)
    network.connect()
    nodes = {node_id: network.add_node(node_id, eds_path()) for node_id in node_ids}
    for node in nodes.values():
        node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
    robot = VirtualRobot(robot_bus, node_ids=node_ids, **robot_options)
    rig = Rig(robot, network, nodes, frames, channel, robot_bus)
    if start:
        robot.start()
        for node_id in node_ids:
            frames.wait_for(0x700 + node_id, lambda m: m.data[0] == 0x7F, what='heartbeat')
            nodes[node_id].sdo[0x1400][5].raw = MASTER_TIMEOUT_MS
    return rig


def statusword(msg: can.Message) -> int:
    return struct.unpack_from('<H', msg.data)[0]


def tpdo1(msg: can.Message) -> tuple[int, int]:
    """(statusword, velocity actual) of a default-mapped TPDO1."""
    return struct.unpack('<Hi', bytes(msg.data))


def operational(rig: Rig, node_id: int = 1, sync: bool = True) -> canopen.RemoteNode:
    """Profile velocity mode, PDO configuration read back, NMT OPERATIONAL, SYNC running.

    ``sync`` false: no SYNC producer is started (the test sends its own).
    """
    node = rig.nodes[node_id]
    node.sdo[0x6060].raw = 3
    node.rpdo.read()
    node.tpdo.read()
    node.nmt.state = 'OPERATIONAL'
    rig.frames.wait_for(0x700 + node_id, lambda m: m.data[0] == 0x05, what='OPERATIONAL')
    if sync:
        rig.start_sync()
    return node


def send_rpdo1(node: canopen.RemoteNode, controlword: int, velocity: int = 0) -> None:
    node.rpdo[1]['Controlword'].raw = controlword
    node.rpdo[1]['Target velocity'].raw = velocity
    node.rpdo[1].transmit()


def wait_state(rig: Rig, node_id: int, state: State, since: float = 0.0,
               timeout: float = TIMEOUT) -> can.Message:
    """Return the first TPDO1 at or after ``since`` whose statusword reports ``state``."""
    return rig.frames.wait_for(0x180 + node_id,
                               lambda m: state_from_statusword(statusword(m)) is state,
                               since=since, timeout=timeout, what=f'reporting {state.value}')


def enable(rig: Rig, node_id: int = 1, velocity: int = 0) -> canopen.RemoteNode:
    """Walk the drive to OPERATION ENABLED by RPDO1, one confirmed transition at a time."""
    node = operational(rig, node_id)
    for controlword, state in zip(ENABLE_SEQUENCE, (State.READY_TO_SWITCH_ON,
                                                    State.SWITCHED_ON,
                                                    State.OPERATION_ENABLED)):
        start = time.monotonic()
        send_rpdo1(node, controlword, velocity)
        wait_state(rig, node_id, state, since=start)
    return node
