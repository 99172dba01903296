"""Reading bags: rosbag2 (MCAP or sqlite3, a bag directory or a bare .mcap/.db3 file) and ROS 1
(``.bag``, through ``rosbags.rosbag1``).  ROS-free: rclpy is imported only by :func:`read_messages`.

:class:`OpenBag` gives rosbags' own message objects (the typestore of ROS 2 Jazzy, or ROS 1 Noetic
for a ``.bag``; same field names as rclpy's classes), which is what the offline estimator reads.
:func:`read_messages` gives rclpy messages, decoded with rclpy's own deserializer
(``rclpy.serialization.deserialize_message`` and the generated message classes), not with rosbags'
decoder: rosbags rejects some valid messages that rclpy/Fast DDS produce (for instance a JointState
with an empty array, where Fast DDS pads 4 bytes and rosbags allows 3); there rosbags only reads the
raw records.

Errors name the problem: :class:`FileNotFoundError` for a missing path, :class:`BagReadError`
(a ``ValueError``) for a path that is not a readable bag, a topic that is not in it, or a
message type whose Python class cannot be imported.
"""
from __future__ import annotations

import importlib
import os
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag1 import ReaderError as ReaderError1
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


class BagReadError(ValueError):
    """The path is not a readable bag, or the bag lacks what was asked for."""


def is_ros1(path: str | os.PathLike[str]) -> bool:
    """A ROS 1 bag (a ``.bag`` file) rather than a rosbag2 one."""
    return Path(path).suffix == ".bag" and Path(path).is_file()


def _open(path: str | os.PathLike[str]) -> Any:
    bag = Path(path)
    if not bag.exists():
        raise FileNotFoundError(f"bag {str(bag)!r} does not exist")
    if is_ros1(bag):
        try:
            reader1 = Reader1(bag)
            reader1.open()
        except (ReaderError1, OSError, KeyError, ValueError) as error:
            raise BagReadError(f"bag {str(bag)!r} is not a readable ROS 1 bag: {error}") from None
        return reader1
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise BagReadError(f"bag {str(bag)!r} is not a rosbag2 bag: no metadata.yaml "
                           f"(not a bag, or a recording that was not finished)")
    try:
        reader = Reader(bag)
        reader.open()
    except (ReaderError, FileNotFoundError, OSError, KeyError, ValueError) as error:
        raise BagReadError(f"bag {str(bag)!r} is not a readable rosbag2 bag (nor a ROS 1 .bag): "
                           f"{error}") from None
    return reader


def _topic_table(reader: Any) -> dict[str, tuple[str, int]]:
    table: dict[str, tuple[str, int]] = {}
    for connection in reader.connections:
        known = table.get(connection.topic)
        count = connection.msgcount + (known[1] if known else 0)
        table[connection.topic] = (connection.msgtype, count)
    return table


def topics(path: str | os.PathLike[str]) -> dict[str, tuple[str, int]]:
    """``{topic: (type name 'pkg/msg/Name', message count)}`` of the bag at ``path``."""
    reader = _open(path)
    try:
        return _topic_table(reader)
    finally:
        reader.close()


def message_class(type_name: str) -> type:
    """The generated Python class of ``pkg/msg/Name`` (rosidl_runtime_py if present, else import)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagReadError(f"message type {type_name!r}: expected 'package/msg/Name'")
    try:  # rosidl_runtime_py where ROS is installed (optional: bag/ is ROS-free), else the import below
        from rosidl_runtime_py.utilities import get_message  # type: ignore[import-not-found]

        return get_message("/".join(parts))
    except ImportError:
        pass
    except (AttributeError, ModuleNotFoundError, ValueError) as error:
        raise BagReadError(f"message type {type_name!r}: cannot import its class: {error}") from None
    package, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError) as error:
        raise BagReadError(f"message type {type_name!r}: cannot import its class: {error}") from None


def _check_topics(table: dict[str, tuple[str, int]], wanted: Collection[str] | None,
                  path: str | os.PathLike[str]) -> set[str] | None:
    if wanted is None:
        return None
    if isinstance(wanted, str):
        wanted = [wanted]
    missing = sorted(set(wanted) - set(table))
    if missing:
        have = ", ".join(sorted(table)) or "no topics"
        raise BagReadError(f"topic(s) {', '.join(missing)} not in bag {str(path)!r} (it has: {have})")
    return set(wanted)


def _prepare(path: str | os.PathLike[str], wanted: Collection[str] | None) -> tuple[Any, list[Any]]:
    """The open reader and the connections to read, after checking ``wanted`` against the bag."""
    reader = _open(path)
    try:
        chosen = _check_topics(_topic_table(reader), wanted, path)
    except BaseException:
        reader.close()
        raise
    return reader, [c for c in reader.connections if chosen is None or c.topic in chosen]


def _raw_records(reader: Any, connections: list[Any]) -> Iterator[tuple[str, str, int, bytes]]:
    try:
        if not connections:
            return
        for connection, t_ns, data in reader.messages(connections=connections):
            yield connection.topic, connection.msgtype, int(t_ns), bytes(data)
    finally:
        reader.close()


def read_raw(path: str | os.PathLike[str], topics: Collection[str] | None = None
             ) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, type name, t_ns, serialized bytes)`` in the bag's time order.

    ``topics``: only these (each must be in the bag); None = all.  The bag is checked before
    this returns, so bad input fails at the call, not at the first ``next()``.
    """
    reader, connections = _prepare(path, topics)
    return _raw_records(reader, connections)


def read_messages(path: str | os.PathLike[str], topics: Collection[str] | None = None
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """``(topic, type name, t_ns, message)`` with rclpy messages, in the bag's time order.

    ``t_ns`` is the bag's (receive) timestamp [ns].  Same checks as :func:`read_raw`; every
    message class is imported up front, so an unknown type fails at the call too.
    """
    from rclpy.serialization import deserialize_message  # rclpy: only this reader's rclpy messages need it

    reader, connections = _prepare(path, topics)
    try:
        classes = {c.msgtype: message_class(c.msgtype) for c in connections}
    except BaseException:
        reader.close()
        raise

    def generate() -> Iterator[tuple[str, str, int, Any]]:
        for topic, type_name, t_ns, data in _raw_records(reader, connections):
            try:
                msg = deserialize_message(data, classes[type_name])
            except Exception as error:  # rclpy raises plain exceptions from C
                raise BagReadError(f"bag {str(path)!r}: topic {topic} at {t_ns} ns: cannot "
                                   f"deserialize {type_name}: {error}") from None
            yield topic, type_name, t_ns, msg

    return generate()


def cdr_prefix(store: Any, data: bytes, type_name: str) -> Any:
    """rosbags' CDR decoding of ``data`` without its final size check.

    Fast DDS aligns an empty float64 array's (absent) elements, rosbags does not: the fields up to
    the first empty array decode right, the later ones may not, and the message ends early (which
    the size check refuses).  For a JointState whose names and positions are all that is read.
    """
    if len(data) < 4 or bytes(data[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError("invalid or unsupported CDR encapsulation")
    msgdef = store.get_msgdef(type_name)
    decode = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    return decode(data[4:], 0, msgdef.cls, store)[0]


class OpenBag:
    """A bag opened once and read as often as needed (a suite bag's metadata.yaml takes 0.75 s to parse).

    ROS-free: :meth:`decode` gives rosbags' message objects (module docstring).  Use as a context manager.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = path
        self._reader = _open(path)
        self.topics = _topic_table(self._reader)
        """``{topic: (type name, message count)}``"""
        self.ros1 = is_ros1(path)
        self._store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_JAZZY)

    def decode(self, topics: Collection[str], lenient: Collection[str] = ()
               ) -> Iterator[tuple[str, str, int, Any]]:
        """``(topic, type name, t_ns, message)`` of ``topics`` (each must be in the bag), in time order.

        Checked at the call: a missing topic or a type the typestore does not know fails here.
        ``lenient``: types decoded without rosbags' final size check (:func:`cdr_prefix`).
        """
        chosen = _check_topics(self.topics, topics, self.path)
        connections = [c for c in self._reader.connections if c.topic in chosen]
        store = self._store
        if self.ros1:  # a ROS 1 bag carries each type's definition: types beyond Noetic's (tf2_msgs) decode too
            for c in connections:
                if c.msgtype not in store.fielddefs and c.msgdef.data:
                    store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        unknown = sorted({c.msgtype for c in connections} - set(store.fielddefs))
        if unknown:
            raise BagReadError(f"bag {str(self.path)!r}: message type(s) {', '.join(unknown)} unknown to rosbags' "
                               f"{'ROS 1' if self.ros1 else 'ROS 2 Jazzy'} typestore")
        strict = store.deserialize_ros1 if self.ros1 else store.deserialize_cdr
        decoders = {c.msgtype: (strict if self.ros1 or c.msgtype not in lenient
                                else lambda data, name: cdr_prefix(store, data, name)) for c in connections}
        return self._generate(connections, decoders)

    def _generate(self, connections: list[Any], decoders: dict[str, Any]) -> Iterator[tuple[str, str, int, Any]]:
        if not connections:
            return
        for connection, t_ns, data in self._reader.messages(connections=connections):
            try:
                msg = decoders[connection.msgtype](data, connection.msgtype)
            except Exception as error:  # rosbags raises assorted errors on a malformed record
                raise BagReadError(f"bag {str(self.path)!r}: topic {connection.topic} at {t_ns} ns: cannot "
                                   f"deserialize {connection.msgtype}: {error}") from None
            yield connection.topic, connection.msgtype, int(t_ns), msg

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> OpenBag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bag_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of a bag: first and last message time [ns], their difference, counts, topics."""
    reader = _open(path)
    try:
        count = int(reader.message_count)
        start = int(reader.start_time) if count else 0
        end = int(reader.end_time) - 1 if count else 0  # rosbags' end_time is exclusive
        return {"path": str(path), "start_ns": start, "end_ns": end, "duration_ns": end - start,
                "message_count": count, "topics": _topic_table(reader)}
    finally:
        reader.close()
