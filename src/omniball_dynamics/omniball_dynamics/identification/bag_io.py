"""rosbag2 bags through ``rosbags`` (no ROS needed): /joint_states in, recorded topics out.

Reading takes any rosbag2 directory (MCAP, as ``ros2 bag record`` writes on Jazzy, or
SQLite 3), whoever wrote it. Writing stores messages already
serialised as CDR (what an rclpy subscription with ``raw=True`` hands over), so recording
costs no decode and re-encode; the connections carry Jazzy's message definitions, which
``ros2 bag info`` / ``play`` and Foxglove need to decode MCAP.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from omniball_common.joint_message import JOINT_NAMES
from omniball_dynamics.identification.errors import BagUnreadable, IdentificationError
from omniball_dynamics.identification.samples import JointSamples

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
STORAGES = ('mcap', 'sqlite3')
#: rosbag2 metadata version written: the one Jazzy's rosbag2 writes and reads.
BAG_VERSION = 8


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class JointStateRead:
    """The roller samples of a bag and what was left out of them (reason → messages)."""

    samples: JointSamples
    messages: int
    skipped: Counter = field(default_factory=Counter)


def read_joint_states(path: str | Path, topic: str = '/joint_states',
                      joints: tuple[str, str] = JOINT_NAMES,
                      require_effort: bool = True) -> JointStateRead:
    """Position, velocity and effort of both rollers from every ``topic`` message.

    Joints are matched by name, in any order and among other joints. A message's time is
    its header stamp, or the bag's receive time where the stamp is zero.

    :raises BagUnreadable: the path is no bag rosbags can open, or a message cannot be
        decoded.
    :raises IdentificationError: no such topic of type JointState, no message naming both
        joints, or (``require_effort``) no effort at all.
    """
    from rosbags.rosbag2 import Reader
    bag = Path(path)
    if not bag.exists():
        raise BagUnreadable(f'{bag}: no such file or directory')
    stamps: list[int] = []
    values: list[tuple[float, ...]] = []
    skipped: Counter = Counter()
    names_seen: set[tuple[str, ...]] = set()
    messages = 0
    try:
        store = _typestore()
        # rosbags' rosbag2 reader itself: its AnyReader would take a directory named
        # `*.bag` for a ROS 1 bag file. sensor_msgs/JointState is the same in every ROS 2
        # distribution, so Jazzy's definition decodes whoever recorded it.
        with Reader(bag) as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            if not connections:
                found = sorted({c.topic for c in reader.connections})
                raise IdentificationError(f'{bag} has no {topic} (topics: '
                                          f'{", ".join(found) or "none"})')
            wrong = [c.msgtype for c in connections if c.msgtype != JOINT_STATE_TYPE]
            if wrong:
                raise IdentificationError(f'{topic} in {bag} is {wrong[0]}, not '
                                          f'{JOINT_STATE_TYPE}')
            for connection, received_ns, raw in reader.messages(connections=connections):
                messages += 1
                msg = store.deserialize_cdr(raw, connection.msgtype)
                row = _roller_values(msg, joints)
                if isinstance(row, str):
                    skipped[row] += 1
                    if row == 'without both joint names':
                        names_seen.add(tuple(msg.name[:8]))
                    continue
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                stamps.append(stamp if stamp > 0 else received_ns)
                values.append(row)
    except IdentificationError:
        raise
    except Exception as error:  # rosbags raises its own classes and plain OSErrors alike
        raise BagUnreadable(f'{bag} cannot be read as a rosbag2 bag: '
                            f'{type(error).__name__}: {error}') from error
    if not values:
        if names_seen:
            raise IdentificationError(
                f'no {topic} message names both {joints[0]} and {joints[1]} (names seen: '
                f'{"; ".join(", ".join(n) for n in sorted(names_seen)[:3])}): give the '
                f'names with --joints')
        raise IdentificationError(f'{topic} in {bag} has no usable message '
                                  f'({messages} messages: {dict(skipped) or "none"})')
    array = np.array(values, dtype=float)
    efforts = array[:, 4:6]
    if require_effort and not np.any(np.isfinite(efforts)):
        raise IdentificationError(
            f'every effort in {topic} is NaN or missing ({len(values)} messages): the drives '
            f'report no torque actual (0x6077), so there is no torque to fit')
    samples = JointSamples(np.array(stamps, dtype=np.int64), array[:, 0:2], array[:, 2:4],
                           efforts)
    return JointStateRead(samples, messages, skipped)


def _roller_values(msg, joints: tuple[str, str]) -> tuple[float, ...] | str:
    """Return (p1, p2, w1, w2, τ1, τ2) of a JointState, or the reason it has none.

    NaN for a field left empty, as REP 103's "unknown".
    """
    names = list(msg.name)
    try:
        index = [names.index(joint) for joint in joints]
    except ValueError:
        return 'without both joint names'
    count = len(names)
    row = []
    for field_name in ('position', 'velocity', 'effort'):
        array = getattr(msg, field_name)
        if len(array) == 0:
            row.extend((math.nan, math.nan))
            continue
        if len(array) != count:
            return f'{field_name} length differs from name'
        row.extend(float(array[i]) for i in index)
    return tuple(row)


class BagRecorder:
    """A rosbag2 bag being written: topics added once, then CDR messages in time order.

    :param path: the bag directory to create (it must not exist).
    :param storage: 'mcap' (Jazzy's default) or 'sqlite3'.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap') -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {STORAGES}, got {storage!r}')
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self._typestore = _typestore()
        self._writer = Writer(Path(path), version=BAG_VERSION, storage_plugin=plugin)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: Counter = Counter()

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare ``topic`` with its type (e.g. 'sensor_msgs/msg/JointState')."""
        self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                               typestore=self._typestore)

    def write(self, topic: str, received_ns: int, cdr: bytes) -> None:
        """One serialised message received at ``received_ns`` [ns since the epoch]."""
        self._writer.write(self._connections[topic], received_ns, cdr)
        self.counts[topic] += 1

    def record(self, topic: str, msgtype: str, received_ns: int, cdr: bytes) -> None:
        """Write one message, declaring its topic with its type on first use.

        Nothing is written once the bag is closed: a subscription can still deliver while
        its node shuts down.
        """
        if self._writer is None:
            return
        if topic not in self._connections:
            self.add_topic(topic, msgtype)
        self.write(topic, received_ns, cdr)

    def close(self) -> None:
        """Finish the bag (metadata.yaml); idempotent."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
