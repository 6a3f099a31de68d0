"""Helpers of the reliability suite (tests/test_reliability_*.py).

- :class:`Suite`: the real nodes (cmd_vel_node, driver_node on its embedded simulator,
  dynamics_node) in the test's ``ros`` context, and a :class:`Probe` of their topics,
  services and /diagnostics in a participant of its own;
- :class:`SocketcandServer`: a minimal socketcand on loopback serving a virtual channel, so
  that a driver in another process (or one whose interface must vanish) reaches emulated
  drives the test controls. python-can's own ``socketcand`` interface is the client: the
  driver opens it like any bus (``can_interface: socketcand``, host and port from python-
  can's ``CAN_CONFIG`` environment variable).
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
import uuid
from typing import Callable

import can
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from support import FrameRecorder, Inbox, stamp_seconds, status_values, wait_for

from omniball_driver.ros.driver_node import DriverNode
from omniball_dynamics.ros.dynamics_node import DynamicsNode
from omniball_kinematics.ros.cmd_vel_node import CmdVelNode
from omniball_sim.robot.virtual_robot import VirtualRobot

JOINTS = ['roller_1_joint', 'roller_2_joint']
TIMEOUT = 10.0
#: Roller speed below which a roller counts as at rest: the driver's standstill speed.
AT_REST = 0.2
#: One roller radian in drive increments: 4096 per motor turn × gear 4 / 2π.
INCREMENTS_PER_RADIAN = 4096 * 4.0 / (2.0 * math.pi)
#: Environment for a node process a test will SIGKILL and start again. Fast DDS's
#: shared-memory transport can leave a killed reader's port behind, and the writers that
#: served it then take seconds (or indefinitely) to deliver to the process that reopens it
#: (eProsima/Fast-DDS#1783, #2811, #5053); the omniball code cannot fix that, so these
#: processes talk UDP on loopback, as the README advises for a robot that must survive a
#: crash and restart of one node.
UDP_ONLY = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
#: driver_node overrides for a test that is not about the heartbeats: the driver and the
#: drives watch each other for 1 s (0x1016) instead of 0.35 s and 0.3 s. With the embedded
#: simulator both share this process, and a loaded machine can hold one of its threads back
#: longer than that while the others run (no stall of the whole process, which both ride
#: through). The driver sets the drives' RPDO deadline 0x1400:05 to master_timeout too.
LENIENT_WATCH = {'heartbeat_timeout': 1.0, 'master_timeout': 1.0}


def overrides(values: dict[str, object]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


class Probe:
    """The test's side of the suite's topics and services (a participant of its own).

    ``truth``: subscribe to sim/ground_truth. The driver builds that message only for a
    listener, on its feedback thread, at 100 Hz: a test that does not read it leaves it off,
    so that a loaded machine has that much more time for the nodes under test.
    """

    def __init__(self, ros, name: str = 'probe', truth: bool = True) -> None:
        self.node = ros.node(name)
        node = self.node
        self.cmd_vel = node.create_publisher(Twist, 'cmd_vel', 10)
        self.setpoint_publisher = node.create_publisher(JointState, 'roller_setpoints', 10)
        self.torque_publisher = node.create_publisher(JointState, 'feedforward_torque', 10)
        self.joint_states = Inbox(node, JointState, 'joint_states', 50)
        self.setpoints = Inbox(node, JointState, 'roller_setpoints', 50)
        self.odom = Inbox(node, Odometry, 'odom', 50)
        self.truth = Inbox(node, Odometry, 'sim/ground_truth', 50) if truth else None
        self.diagnostics = Inbox(node, DiagnosticArray, '/diagnostics', 50)
        self.enable_client = node.create_client(SetBool, 'driver_node/enable')
        self.reset_client = node.create_client(Trigger, 'driver_node/reset_faults')

    # -- commands -------------------------------------------------------------------------
    def twist(self, vx: float, vy: float = 0.0, wz: float = 0.0) -> None:
        msg = Twist()
        msg.linear.x, msg.linear.y, msg.angular.z = vx, vy, wz
        self.cmd_vel.publish(msg)

    def setpoint(self, w1: float, w2: float) -> None:
        self.setpoint_publisher.publish(JointState(name=list(JOINTS), velocity=[w1, w2]))

    def torque(self, t1: float, t2: float) -> None:
        self.torque_publisher.publish(JointState(name=list(JOINTS), effort=[t1, t2]))

    def call(self, client, request):
        assert client.wait_for_service(timeout_sec=TIMEOUT), f'{client.srv_name} not offered'
        future = client.call_async(request)
        wait_for(future.done, TIMEOUT, f'{client.srv_name} answer')
        return future.result()

    def enable(self, on: bool = True) -> SetBool.Response:
        return self.call(self.enable_client, SetBool.Request(data=on))

    def reset_faults(self) -> Trigger.Response:
        return self.call(self.reset_client, Trigger.Request())

    # -- observations ---------------------------------------------------------------------
    def status(self, suffix: str) -> dict[str, object]:
        return status_values(self.diagnostics.messages, suffix)

    def wait_status(self, suffix: str, condition: Callable[[dict], bool], what: str,
                    timeout: float = TIMEOUT) -> dict[str, object]:
        """Wait for the newest status ending in ``suffix`` to satisfy ``condition``."""
        self.diagnostics.wait_for(lambda m: condition(status_values(m, suffix)), timeout, what)
        return self.status(suffix)

    def speeds(self) -> list[float] | None:
        last = self.joint_states.last()
        return list(last.velocity) if last is not None and list(last.name) == JOINTS else None

    def wait_speeds(self, condition: Callable[[list[float]], bool], what: str,
                    keep: Callable[[], None] | None = None,
                    timeout: float = TIMEOUT) -> float:
        """Wait for joint_states whose speeds satisfy ``condition``.

        ``keep`` runs at each one (e.g. to keep a command fresh). Returns the arrival time of
        that message.
        """
        def check(messages: list) -> bool:
            if keep is not None:
                keep()
            last = messages[-1] if messages else None
            return (last is not None and list(last.name) == JOINTS
                    and condition(list(last.velocity)))
        self.joint_states.wait_for(check, timeout, what)
        return self.joint_states.times[-1]


class Stream:
    """Publishes ``send()`` at ``rate`` on a thread of its own while open.

    As a teleop or cmd_vel_node would: the command stays fresh while the test waits for
    something else.
    """

    def __init__(self, send: Callable[[], None], rate: float = 50.0) -> None:
        self._send = send
        self._period = 1.0 / rate
        self._stop = threading.Event()
        self.last_sent = time.monotonic()
        self._thread = threading.Thread(target=self._run, name='command-stream')

    def __enter__(self) -> Stream:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def stop(self) -> float:
        """End the stream; returns when the last command was sent (monotonic)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        return self.last_sent

    def _run(self) -> None:
        while True:
            self._send()
            self.last_sent = time.monotonic()
            # Pacing the stream (a command rate), not a synchronisation.
            if self._stop.wait(self._period):
                return


def at_rest(speeds: list[float]) -> bool:
    return all(abs(speed) < AT_REST for speed in speeds)


def near(expected: list[float], tolerance: float) -> Callable[[list[float]], bool]:
    return lambda speeds: all(abs(s - e) <= tolerance for s, e in zip(speeds, expected))


def settled_since(inbox: Inbox, since: float, condition: Callable[[object], bool]) -> float | None:
    """Return when (monotonic) the messages after ``since`` came to satisfy ``condition``.

    That is, when the state of the first message stamped after ``since`` from which on every
    message satisfies ``condition`` was published; None if the last one does not.

    By header stamp, not arrival: a reliable reader holds back the samples after a lost
    one until the repair comes, and they then arrive together, long after they were sent.
    """
    with inbox._lock:
        stamped = sorted((published_at(m), i, m) for i, m in enumerate(inbox.messages))
    settled = None
    for published, _, msg in stamped:
        if published < since:
            continue
        if condition(msg):
            settled = published if settled is None else settled
        else:
            settled = None
    return settled


def published_at(msg) -> float:
    """Return the monotonic time a message was stamped.

    To compare with this process's time.monotonic() readings.
    """
    return stamp_seconds(msg) + time.monotonic() - time.time()


class Suite:
    """cmd_vel_node, driver_node (embedded simulator) and dynamics_node, as bringup runs them.

    In the test's ``ros`` context; pass None to leave one out, or its overrides.
    ``truth``: the probe reads sim/ground_truth (see :class:`Probe`).
    """

    def __init__(self, ros, driver: dict | None = None, cmd_vel: dict | None = None,
                 dynamics: dict | None = None, probe: bool = True, truth: bool = True) -> None:
        self.ros = ros
        self.driver: DriverNode | None = None
        self.cmd_vel: CmdVelNode | None = None
        self.dynamics: DynamicsNode | None = None
        if driver is not None:
            self.driver = ros.add(DriverNode(context=ros.context, parameter_overrides=overrides(
                {'can_interface': 'virtual', **driver})))
        if cmd_vel is not None:
            self.cmd_vel = ros.add(CmdVelNode(context=ros.context,
                                              parameter_overrides=overrides(cmd_vel)))
        if dynamics is not None:
            self.dynamics = ros.add(DynamicsNode(context=ros.context,
                                                 parameter_overrides=overrides(dynamics)))
        self.probe = Probe(ros, truth=truth) if probe else None

    @property
    def robot(self) -> VirtualRobot:
        return self.driver.simulator.robot

    def wait_ready(self) -> Probe:
        """Every node's topics matched with the probe; the drives enabled (enable_on_start)."""
        probe, ros = self.probe, self.ros
        if self.cmd_vel is not None:
            ros.wait_for_subscribers(probe.cmd_vel)
            ros.wait_for_publishers(probe.setpoints.subscription)
        if self.driver is not None:
            ros.wait_for_publishers(probe.joint_states.subscription)
            if self.cmd_vel is None:
                ros.wait_for_subscribers(probe.setpoint_publisher)
            wait_for(lambda: self.driver.controller.status().enabled, TIMEOUT,
                     'drives enabled on start')
            if probe.truth is not None:
                probe.truth.wait_for(bool, TIMEOUT, 'a first sim/ground_truth')
        if self.dynamics is not None:
            ros.wait_for_publishers(probe.odom.subscription)
            probe.odom.wait_for(bool, TIMEOUT, 'a first odom')
        ros.wait_for_delivery('/diagnostics')
        return probe

    def drive_states(self) -> list[str]:
        robot = self.robot
        return [robot.cia402_state(node_id).value for node_id in robot.node_ids]


def target_velocities(recorder: FrameRecorder, node_id: int, since: float = 0.0) -> list[int]:
    """0x60FF of every RPDO1 (controlword u16, target velocity i32) the master sent."""
    return [int.from_bytes(bytes(m.data[2:6]), 'little', signed=True)
            for m in recorder.matching(0x200 + node_id, since) if len(m.data) == 6]


def torque_offsets(recorder: FrameRecorder, node_id: int, since: float = 0.0) -> list[int]:
    """0x60B2 of every RPDO2 (torque offset i16) the master sent."""
    return [int.from_bytes(bytes(m.data[0:2]), 'little', signed=True)
            for m in recorder.matching(0x300 + node_id, since) if len(m.data) == 2]


# -- socketcand ---------------------------------------------------------------------------------
def _frame_text(msg: can.Message) -> str | None:
    """Return a frame as socketcand's raw mode sends it to the client (None: not expressible)."""
    if msg.is_error_frame:
        return f'< error {msg.arbitration_id:08X} {msg.timestamp:.6f} >'
    if msg.is_remote_frame:
        return None
    can_id = f'{msg.arbitration_id:08X}' if msg.is_extended_id else f'{msg.arbitration_id:03X}'
    return f'< frame {can_id} {msg.timestamp:.6f} {bytes(msg.data).hex().upper()} >'


def _sent_frame(text: str) -> can.Message | None:
    """Return a client's ``< send id dlc b0 b1 … >`` as a frame (None: another command)."""
    tokens = text.strip('<> ').split()
    if len(tokens) < 3 or tokens[0] != 'send':
        return None
    length = int(tokens[2], 16)
    return can.Message(arbitration_id=int(tokens[1], 16), is_extended_id=len(tokens[1]) == 8,
                       data=bytes(int(b, 16) for b in tokens[3:3 + length]))


class _Link:
    """One client connection: handshake, then frames both ways between it and the channel."""

    def __init__(self, server: SocketcandServer, connection: socket.socket) -> None:
        self._server = server
        self._socket = connection
        self._socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._socket.settimeout(0.1)
        self._buffer = ''
        self._closed = threading.Event()
        self._bus: can.BusABC | None = None
        self._forwarding = threading.Event()
        self._reader = threading.Thread(target=self._from_client, name='socketcand-link')
        self._writer = threading.Thread(target=self._to_client, name='socketcand-link-out')
        self._reader.start()

    def _messages(self) -> list[str]:
        """Complete ``< … >`` messages received so far (waits up to 0.1 s for more)."""
        try:
            data = self._socket.recv(4096)
        except socket.timeout:
            return []
        except OSError:
            self._closed.set()
            return []
        if not data:
            self._closed.set()
            return []
        self._buffer += data.decode('ascii')
        messages = []
        while (end := self._buffer.find('>')) != -1:
            start = self._buffer.find('<')
            messages.append(self._buffer[start:end + 1])
            self._buffer = self._buffer[end + 1:]
        return messages

    def _expect(self, command: str) -> bool:
        deadline = time.monotonic() + TIMEOUT
        while not self._closed.is_set() and time.monotonic() < deadline:
            for message in self._messages():
                if message.startswith(f'< {command}'):
                    return True
        return False

    def _from_client(self) -> None:
        try:
            self._socket.sendall(b'< hi >')
            if not self._expect('open'):
                return
            if not self._server.available.is_set():
                # What socketcand answers when the CAN interface has gone.
                self._socket.sendall(b'< error could not open bus >')
                return
            self._socket.sendall(b'< ok >')
            if not self._expect('rawmode'):
                return
            self._bus = can.Bus(interface='virtual', channel=self._server.channel,
                                receive_own_messages=False)
            self._socket.sendall(b'< ok >')
            while not self._closed.is_set():
                for message in self._messages():
                    frame = _sent_frame(message)
                    if frame is None:
                        continue
                    self._server.record(frame)
                    self._bus.send(frame)
                    # Frames go to the client only once it has spoken after the handshake,
                    # so that no frame joins its read of the last '< ok >'.
                    if not self._forwarding.is_set():
                        self._forwarding.set()
                        self._writer.start()
        except OSError:
            pass
        finally:
            self._closed.set()

    def _to_client(self) -> None:
        while not self._closed.is_set():
            msg = self._bus.recv(timeout=0.05)
            text = None if msg is None else _frame_text(msg)
            if text is None:
                continue
            try:
                self._socket.sendall(text.encode('ascii'))
            except OSError:
                self._closed.set()

    def close(self) -> None:
        self._closed.set()
        try:
            self._socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._reader.join()
        if self._forwarding.is_set():
            self._writer.join()
        self._socket.close()
        if self._bus is not None:
            self._bus.shutdown()


class SocketcandServer:
    """socketcand on 127.0.0.1 (an ephemeral port) for one in-process virtual channel.

    :meth:`vanish` makes the interface disappear: open connections drop and new ones are
    refused at ``< open >``, as socketcand does for a missing interface; :meth:`restore`
    brings it back. Frames the clients sent are kept with their arrival time.
    """

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.available = threading.Event()
        self.available.set()
        self.received: list[tuple[float, can.Message]] = []
        #: When each client connected (an attempt to open the bus).
        self.connection_times: list[float] = []
        self._lock = threading.Lock()
        self._links: list[_Link] = []
        self._stop = threading.Event()
        self._listener = socket.create_server(('127.0.0.1', 0))
        self._listener.settimeout(0.1)
        self.port = self._listener.getsockname()[1]
        self._thread = threading.Thread(target=self._accept, name='socketcand-accept')
        self._thread.start()

    @property
    def connections(self) -> int:
        with self._lock:
            return len(self.connection_times)

    def can_config(self) -> str:
        """Return the value of python-can's CAN_CONFIG environment variable for a client."""
        # tcp_tune: TCP_NODELAY and TCP_QUICKACK, or Nagle's algorithm holds back small frames
        # (an SDO request waits ~50 ms for the ACK of the one before).
        return json.dumps({'host': '127.0.0.1', 'port': self.port, 'tcp_tune': True})

    def record(self, msg: can.Message) -> None:
        with self._lock:
            self.received.append((time.monotonic(), msg))

    def arrival_times(self, since: float = 0.0) -> list[float]:
        """When each frame from the clients arrived, from ``since`` on."""
        with self._lock:
            return [t for t, _ in self.received if t >= since]

    def sent_by_master(self, can_id: int, since: float = 0.0) -> list[tuple[float, can.Message]]:
        with self._lock:
            return [(t, m) for t, m in self.received if m.arbitration_id == can_id and t >= since]

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                connection, _ = self._listener.accept()
            except socket.timeout:
                continue
            with self._lock:
                self.connection_times.append(time.monotonic())
                self._links.append(_Link(self, connection))

    def vanish(self) -> None:
        """Drop every connection and refuse new ones: the interface is gone."""
        self.available.clear()
        self._close_links()

    def restore(self) -> None:
        self.available.set()

    def _close_links(self) -> None:
        with self._lock:
            links, self._links = self._links, []
        for link in links:
            link.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._listener.close()
        self._close_links()


def unique_channel(name: str) -> str:
    return f'reliability-{name}-{uuid.uuid4().hex[:8]}'
