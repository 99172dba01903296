"""``/tf`` and ``/tf_static`` for a bag, from the ``/robot_description`` and ``/joint_states`` it records (ROS-free).

What robot_state_publisher would have published, computed by the recorder from the serialized
messages it writes anyway: the URDF (std_msgs/String) is parsed once (:class:`~puma_uncertainty.robot.urdf_tree.UrdfTree`),
each joint state (sensor_msgs/JointState, CDR) is read for its stamp, names and positions, and a
batch of them becomes one tf2_msgs/TFMessage per state: the transform of every moving joint
(parent link -> child link), stamped with the joint state's stamp.  The fixed joints' transforms
go into ``/tf_static`` once per URDF, stamped with the first joint state's stamp.  Every link of
the URDF is then in one tree under its root (``base_link`` for every arm ``puma_sim`` publishes).

Rate: at most ``rate`` transforms per second of stamp time in the long run (robot_state_publisher's
``publish_frequency``): each kept state sets the next one's due time a period later, and a state
up to a quarter period early is kept, so a stream at ``rate`` whose stamps jitter by less than an
eighth of a period either way loses none, and a faster one is thinned to ``rate`` (a 100 Hz stream
to every other state at 50 Hz).  A stamp before the last kept one (a clock started again) starts
the schedule anew.  0 keeps every state.

Cheap by construction (the recorder's CPU is the budget): a joint state's names are parsed once
and then recognised by their bytes (CDR padding bytes are uninitialised, so the comparison skips
them), the positions are read with one ``numpy.frombuffer``, the forward kinematics runs on a
batch (numpy), and :class:`TFMessageLayout` fills copies of a prepared byte layout of the
TFMessage (the frame names do not change) with only the stamps and the 7 numbers per transform.

Bad input never stops the recording: a bag without ``/robot_description`` or without
``/joint_states`` gets no ``/tf`` and :meth:`BagTransforms.finish` says so once; a URDF that cannot
be parsed, or whose joints a joint state does not name, is refused with one line naming them;
a joint state that cannot be read, or with non-finite positions, is skipped (said once).
Joint states that arrive before the URDF wait for it (the latest :data:`MAX_PENDING`).
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from puma_uncertainty.bag.writer import BagWriter
from puma_uncertainty.robot.urdf_tree import UrdfTree

__all__ = ["BagTransforms", "JointStateReader", "MAX_PENDING", "TF_STATIC_TOPIC", "TF_TOPIC", "TF_TYPE",
           "TFMessageLayout", "string_data"]

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TF_TYPE = "tf2_msgs/msg/TFMessage"
MAX_PENDING = 1000
"""joint states kept while the URDF has not arrived (the latest ones)"""
_ZERO = QosTime(0, 0)
# The QoS robot_state_publisher offers (tf2's broadcasters): ros2 bag play re-publishes /tf_static latched.
TF_QOS, TF_STATIC_QOS = (
    Qos(history=QosHistory.KEEP_LAST, depth=depth, reliability=QosReliability.RELIABLE, durability=durability,
        deadline=_ZERO, lifespan=_ZERO, liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_ZERO,
        avoid_ros_namespace_conventions=False)
    for depth, durability in ((100, QosDurability.VOLATILE), (1, QosDurability.TRANSIENT_LOCAL)))

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_CDR_LE = b"\x00\x01"  # encapsulation: plain CDR, little endian


def _align(offset: int, size: int) -> int:
    """``offset`` rounded up to a multiple of ``size`` counted from the CDR body (byte 4)."""
    return 4 + -(-(offset - 4) // size) * size


def _string(data: bytes, offset: int) -> tuple[str, int, int]:
    """(text, end of its bytes, next 4-aligned offset) of the CDR string at ``offset``."""
    (length,) = _U32.unpack_from(data, offset)
    end = offset + 4 + length
    if length < 1 or end > len(data) or data[end - 1] != 0:
        raise ValueError(f"a string at byte {offset} runs past the message or lacks its NUL")
    return data[offset + 4:end - 1].decode("utf-8"), end, _align(end, 4)


def string_data(data: bytes) -> str:
    """The ``data`` of a serialized std_msgs/String."""
    if data[:2] != _CDR_LE:
        raise ValueError("not a little-endian CDR message")
    return _string(data, 4)[0]


class JointStateReader:
    """Stamp [ns], names and positions of serialized sensor_msgs/JointState messages (CDR, little
    endian).  The bytes from the frame id to the positions are parsed once per layout; a message
    whose strings equal the last layout's (padding aside) is read at once from its offsets."""

    def __init__(self) -> None:
        self._segments: tuple[tuple[int, bytes], ...] = ()
        self._names: tuple[str, ...] = ()
        self._positions_at = 0

    def read(self, data: bytes) -> tuple[int, tuple[str, ...], NDArray[np.float64]]:
        """``ValueError`` for a message that is not a JointState with a position per name."""
        if data[:2] != _CDR_LE or len(data) < 12:
            raise ValueError("not a little-endian CDR JointState")
        sec, nanosec = _STAMP.unpack_from(data, 4)
        stamp = sec * 1_000_000_000 + nanosec
        if not self._segments:
            self._parse_layout(data)
        for at, text in self._segments:  # a plain loop: a generator costs more than the comparisons
            if not data.startswith(text, at):
                self._parse_layout(data)
                break
        n = len(self._names)
        if len(data) < self._positions_at + 8 * n:
            raise ValueError("a JointState shorter than its positions")
        return stamp, self._names, np.frombuffer(data, "<f8", n, self._positions_at)

    def _parse_layout(self, data: bytes) -> None:
        try:
            segments = []
            _, end, offset = _string(data, 12)
            segments.append((12, data[12:end]))
            (count,) = _U32.unpack_from(data, offset)
            segments.append((offset, data[offset:offset + 4]))
            offset += 4
            names = []
            for _ in range(count):
                name, end, following = _string(data, offset)
                segments.append((offset, data[offset:end]))
                names.append(name)
                offset = following
            (positions,) = _U32.unpack_from(data, offset)
        except struct.error:
            raise ValueError("a JointState cut short") from None
        if positions != count:
            raise ValueError(f"a JointState with {count} names and {positions} positions")
        segments.append((offset, data[offset:offset + 4]))
        self._segments, self._names = tuple(segments), tuple(names)
        self._positions_at = _align(offset + 4, 8)


def _string_bytes(text: str) -> bytes:
    raw = text.encode("utf-8") + b"\x00"
    return _U32.pack(len(raw)) + raw


class TFMessageLayout:
    """The CDR bytes of tf2_msgs/TFMessage messages with a fixed list of (parent, child) frames.

    The frame names and every padding byte are laid out once, with the byte offsets of each
    transform's stamp and 7 doubles; :meth:`pack` fills a copy of that layout per message (the
    doubles of a whole batch are converted to bytes at once)."""

    def __init__(self, frames: Sequence[tuple[str, str]]) -> None:
        self.frames = tuple(frames)
        template = bytearray(_CDR_LE + b"\x00\x00" + _U32.pack(len(self.frames)))
        offsets = []
        for parent, child in self.frames:
            template += bytes(_align(len(template), 4) - len(template))
            stamp_at = len(template)  # int32 sec, uint32 nanosec
            template += bytes(8) + _string_bytes(parent)
            template += bytes(_align(len(template), 4) - len(template)) + _string_bytes(child)
            template += bytes(_align(len(template), 8) - len(template))
            offsets.append((stamp_at, len(template)))  # then translation x, y, z, rotation x, y, z, w
            template += bytes(56)
        self.size = len(template)
        self._template = bytes(template)
        self._offsets = tuple(offsets)

    def pack(self, stamps: Sequence[int], translations: NDArray[np.float64],
             quaternions: NDArray[np.float64]) -> list[bytes]:
        """One message per stamp [ns] (N integers), with translations (N, m, 3) and quaternions
        (N, m, 4) of the m :attr:`frames`."""
        values = memoryview(np.concatenate([translations, quaternions], axis=2).astype("<f8").tobytes())
        out, at = [], 0
        for stamp in stamps:
            sec, nanosec = divmod(int(stamp), 1_000_000_000)
            message = bytearray(self._template)
            for stamp_at, values_at in self._offsets:
                _STAMP.pack_into(message, stamp_at, sec, nanosec)
                message[values_at:values_at + 56] = values[at:at + 56]
                at += 56
            out.append(bytes(message))
        return out


@dataclass
class _Robot:
    """One URDF and what is prepared for it."""

    tree: UrdfTree
    moving: TFMessageLayout
    static: TFMessageLayout
    columns: dict[tuple[str, ...], NDArray[np.intp] | None]
    """per joint-name tuple: the columns of tree.actuated in it (None: refused)"""
    static_written: bool = False


class BagTransforms:
    """Computes and writes ``/tf`` and ``/tf_static`` into ``writer`` (module docstring).

    The recorder hands over every recorded ``robot_description_topic`` and ``joint_state_topic``
    message (:meth:`message`), then calls :meth:`flush` after a burst (the messages are taken in
    batches) and :meth:`finish` before it closes the bag.  ``warn(text)`` receives the one-line
    reasons.  Not thread-safe: the recorder calls it under its own lock.
    """

    def __init__(self, writer: BagWriter, warn: Callable[[str], None], *, rate: float = 50.0,
                 joint_state_topic: str = "/joint_states", robot_description_topic: str = "/robot_description") -> None:
        if not (rate >= 0 and np.isfinite(rate)):
            raise ValueError(f"rate={rate!r}: expected a finite rate >= 0 [Hz] (0: every joint state)")
        self._writer = writer
        self._warn = warn
        self.joint_state_topic = joint_state_topic
        self.robot_description_topic = robot_description_topic
        self._period = int(round(1e9 / rate)) if rate > 0 else 0
        self._due: int | None = None
        self._last = 0
        self._reader = JointStateReader()
        self._robot: _Robot | None = None
        self._description: str | None = None
        self._pending: list[tuple[int, tuple[str, ...], NDArray[np.float64]]] = []
        self._seen_states = False
        self._said: set[str] = set()
        self._stopped: str | None = None
        self.written: dict[str, int] = {TF_TOPIC: 0, TF_STATIC_TOPIC: 0}

    def _say(self, key: str, text: str) -> None:
        if key not in self._said:
            self._said.add(key)
            self._warn(text)

    # -- input ----------------------------------------------------------------------------------
    def message(self, topic: str, data: bytes) -> None:
        """A recorded message: the URDF or a joint state (other topics are ignored)."""
        if self._stopped is not None:
            return
        data = data if isinstance(data, bytes) else bytes(data)
        if topic == self.joint_state_topic:
            self._seen_states = True
            try:
                self._pending.append(self._reader.read(data))
            except ValueError as error:
                self._say("unreadable", f"no /tf for a {topic} message: {error} (said once)")
        elif topic == self.robot_description_topic:
            self._set_description(data)

    def _set_description(self, data: bytes) -> None:
        try:
            text = string_data(data)
        except (ValueError, UnicodeDecodeError, struct.error) as error:
            self._say("description", f"no /tf: {self.robot_description_topic} is not a readable string ({error})")
            return
        if text == self._description:
            return
        self._description = text
        try:
            tree = UrdfTree.from_text(text)
        except ValueError as error:
            self._robot = None
            self._say(f"urdf:{text}", f"no /tf: the URDF of {self.robot_description_topic} is refused: {error}")
            return
        self._robot = _Robot(tree, TFMessageLayout([(j.parent, j.child) for j in tree.moving]),
                             TFMessageLayout([(j.parent, j.child) for j in tree.fixed]), {})

    def stop(self, reason: str) -> None:
        """Compute no more transforms (e.g. another node publishes ``/tf``): say ``reason`` once."""
        if self._stopped is None:
            self._stopped = reason
            self._pending.clear()
            self._warn(reason)

    # -- output ---------------------------------------------------------------------------------
    def flush(self, t_ns: int) -> None:
        """Write the transforms of the joint states received so far, at record time ``t_ns`` [ns]."""
        robot = self._robot
        if robot is None or not self._pending:
            del self._pending[:-MAX_PENDING]
            return
        pending, self._pending = self._pending, []
        start = 0
        for end in range(1, len(pending) + 1):  # runs of one name layout (usually the whole burst)
            if end == len(pending) or pending[end][1] is not pending[start][1]:
                self._write_run(robot, pending[start:end], t_ns)
                start = end

    def _columns(self, robot: _Robot, names: tuple[str, ...]) -> NDArray[np.intp] | None:
        if names not in robot.columns:
            index = {name: i for i, name in enumerate(names)}
            missing = [j for j in robot.tree.actuated if j not in index]
            robot.columns[names] = None if missing else np.array([index[j] for j in robot.tree.actuated], np.intp)
            if missing:
                self._say(f"names:{id(robot)}:{names}",
                          f"no /tf: the URDF's joints {', '.join(missing)} are not in {self.joint_state_topic} "
                          f"(it names {', '.join(names) or 'none'})")
        return robot.columns[names]

    def _keep(self, stamps: list[int]) -> list[int]:
        """Indices of the stamps kept at the rate (module docstring)."""
        if not self._period:
            return list(range(len(stamps)))
        kept, early = [], self._period // 4
        for i, stamp in enumerate(stamps):
            if self._due is None or stamp < self._last:  # the first, or a clock started again
                due = stamp
            elif stamp >= self._due - early:
                due = max(self._due, stamp)  # a late state moves the schedule: no catching up
            else:
                continue
            kept.append(i)
            self._last, self._due = stamp, due + self._period
        return kept

    def _write_run(self, robot: _Robot, run: list, t_ns: int) -> None:
        columns = self._columns(robot, run[0][1])
        if columns is None:
            return
        kept = self._keep([state[0] for state in run])
        if not kept:
            return
        stamps = [run[i][0] for i in kept]
        positions = np.array([run[i][2] for i in kept])[:, columns]
        if not np.isfinite(positions).all():
            self._say("finite", f"no /tf for {self.joint_state_topic} messages with non-finite positions (said once)")
            finite = np.isfinite(positions).all(axis=1)
            stamps, positions = [s for s, ok in zip(stamps, finite.tolist()) if ok], positions[finite]
            if not stamps:
                return
        if not robot.static_written:
            robot.static_written = True
            if robot.tree.fixed:
                translations, quaternions = robot.tree.static_transforms()
                self._write(TF_STATIC_TOPIC, robot.static.pack(stamps[:1], translations[None], quaternions[None]),
                            t_ns, TF_STATIC_QOS)
        if robot.tree.moving:
            translations, quaternions = robot.tree.moving_transforms(positions)
            self._write(TF_TOPIC, robot.moving.pack(stamps, translations, quaternions), t_ns, TF_QOS)

    def _write(self, topic: str, messages: list[bytes], t_ns: int, qos: Qos) -> None:
        if not self._writer.has_topic(topic):
            self._writer.add_topic(topic, TF_TYPE, [qos])
        for data in messages:
            self._writer.write(topic, data, t_ns)
        self.written[topic] += len(messages)

    def finish(self) -> None:
        """Say once why the bag got no ``/tf``, if it got none for want of an input."""
        if self._stopped is not None or self.written[TF_TOPIC] or self.written[TF_STATIC_TOPIC]:
            return
        missing = [topic for topic, seen in ((self.robot_description_topic, self._description is not None),
                                             (self.joint_state_topic, self._seen_states)) if not seen]
        if missing:
            self._say("missing", f"no /tf in the bag: {' and '.join(missing)} not recorded "
                                 f"(the transforms come from the URDF and the joint states)")
