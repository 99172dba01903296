"""A rosbag2 writer for already serialized (CDR) messages: no decoding, no re-encoding.

Built on ``rosbags.rosbag2.Writer`` (rosbag2 metadata version 9, the version ROS 2 Jazzy's
``ros2 bag`` writes and reads), MCAP storage by default, sqlite3 on request.  The message
definitions an MCAP file carries as schemas (and the type hashes of metadata.yaml) come from
rosbags' ROS 2 Jazzy typestore; a type missing there is described from its ``.msg`` file in
the ament index (share/<package>/msg/<Name>.msg), and a type found nowhere is refused with a
:class:`BagWriteError` naming it, before anything of it is written.

ROS-free: offered QoS profiles may be rclpy ``QoSProfile`` objects (read by attribute, rclpy
is not imported) or rosbags ``Qos`` tuples.  Thread-safe: every public method holds one lock,
and sqlite3 storage (whose connection is bound to the thread that opened it) is driven from one
worker thread of the writer's own, so any thread may call ``write``.
Timestamps are integer nanoseconds (receive time for a recorder).
"""
from __future__ import annotations

import os
import re
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.typesys.store import Typestore

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
# The file each storage plugin writes inside the bag directory.
STORAGE_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
ROSBAG2_VERSION = 9  # Jazzy's metadata version (offered QoS as a YAML list)

_TYPE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$")


class BagWriteError(ValueError):
    """A bag cannot be written as asked (bad path, storage, type, topic or state)."""


def normalize_type_name(type_name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name``; anything else is refused."""
    match = _TYPE_NAME.match(type_name or "")
    if match is None:
        raise BagWriteError(f"message type {type_name!r}: expected 'package/msg/Name'")
    return f"{match.group(1)}/msg/{match.group(3)}"


def _qos_time(duration: Any) -> QosTime:
    """An rclpy Duration (or integer ns, or (sec, nsec)) as rosbags' QosTime."""
    if isinstance(duration, QosTime):
        return duration
    if isinstance(duration, tuple):
        return QosTime(int(duration[0]), int(duration[1]))
    ns = int(getattr(duration, "nanoseconds", duration))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _enum_value(policy: Any) -> int:
    return int(getattr(policy, "value", policy))


def to_rosbags_qos(profile: Any) -> Qos:
    """An rclpy ``QoSProfile`` (duck-typed) or a rosbags ``Qos`` as a rosbags ``Qos``.

    rclpy's policy enums carry the rmw values, which are the numbering rosbags uses too.
    """
    if isinstance(profile, Qos):
        return profile
    try:
        return Qos(
            history=QosHistory(_enum_value(profile.history)),
            depth=int(profile.depth),
            reliability=QosReliability(_enum_value(profile.reliability)),
            durability=QosDurability(_enum_value(profile.durability)),
            deadline=_qos_time(profile.deadline),
            lifespan=_qos_time(profile.lifespan),
            liveliness=QosLiveliness(_enum_value(profile.liveliness)),
            liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
        )
    except (AttributeError, TypeError, ValueError) as error:
        raise BagWriteError(f"offered QoS profile {profile!r}: cannot convert ({error})") from None


def _ament_msg_file(type_name: str) -> Path | None:
    """share/<pkg>/msg/<Name>.msg on AMENT_PREFIX_PATH (or beside the interpreter), if any."""
    package, _, name = type_name.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    for prefix in prefixes:
        candidate = Path(prefix) / "share" / package / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


class TypeDescriber:
    """Message definitions (msgdef text, RIHS01 hash) from the Jazzy typestore or .msg files."""

    def __init__(self, typestore: Typestore | None = None) -> None:
        self.typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._lock = threading.Lock()

    def _register_from_msg_files(self, type_name: str) -> None:
        pending = [type_name]
        found: dict[str, Any] = {}
        while pending:
            name = pending.pop()
            if name in found or name in self.typestore.fielddefs:
                continue
            path = _ament_msg_file(name)
            if path is None:
                raise BagWriteError(
                    f"message type {type_name!r}: cannot describe it (needed for the bag's schema): "
                    f"{name!r} is neither in rosbags' ROS 2 Jazzy typestore nor a .msg file in the "
                    f"ament index")
            try:
                types = get_types_from_msg(path.read_text(), name)
            except Exception as error:  # rosbags' parser raises its own error types
                raise BagWriteError(f"message type {name!r}: cannot parse {path}: {error}") from None
            found.update(types)
            pending.extend(_referenced_types(types))
        try:
            self.typestore.register(found)
        except Exception as error:
            raise BagWriteError(f"message type {type_name!r}: cannot register its definition: {error}") from None

    def describe(self, type_name: str) -> tuple[str, str]:
        """(message definition text, RIHS01 type hash) of ``type_name`` (``pkg/msg/Name``)."""
        name = normalize_type_name(type_name)
        with self._lock:
            if name not in self.typestore.fielddefs:
                self._register_from_msg_files(name)
            try:
                msgdef, _ = self.typestore.generate_msgdef(name, ros_version=2)
                return msgdef, self.typestore.hash_rihs01(name)
            except Exception as error:
                raise BagWriteError(f"message type {name!r}: cannot describe it: {error}") from None


def _referenced_types(types: Mapping[str, Any]) -> Iterable[str]:
    """Names of the message types that the field definitions of ``types`` refer to."""
    def walk(node: Any) -> Iterable[str]:
        if isinstance(node, str):
            if _TYPE_NAME.match(node) and "/msg/" in node:
                yield node
        elif isinstance(node, (tuple, list)):
            for item in node:
                yield from walk(item)
        elif hasattr(node, "value") and not isinstance(node, (int, float)):
            yield from walk(node.value)

    for _, fields in types.values():
        yield from walk(fields)


class BagWriter:
    """Writes raw serialized messages into a new rosbag2 bag directory ``path``.

    ``add_topic`` registers a topic's type (and the QoS its publishers offered) once;
    ``write`` appends one serialized message; ``close`` writes the storage's index and
    metadata.yaml, after which the bag is complete.  Until ``close`` the directory holds no
    metadata.yaml, so an interrupted bag is never taken for a complete one.
    """

    def __init__(self, path: str | os.PathLike[str], storage: str = "mcap", *,
                 describer: TypeDescriber | None = None,
                 custom_data: Mapping[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise BagWriteError(f"storage {storage!r}: expected one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagWriteError(f"bag path {str(self.path)!r} exists already: not overwriting")
        if not self.path.parent.is_dir():
            raise BagWriteError(f"bag path {str(self.path)!r}: parent directory does not exist")
        self.storage = storage
        self._describer = describer or TypeDescriber()
        self._lock = threading.Lock()
        self._writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        # sqlite3 objects may only be used by the thread that created them
        self._worker = ThreadPoolExecutor(1, "bag-writer") if storage == "sqlite3" else None
        try:
            self._call(self._writer.open)
        except (WriterError, OSError) as error:
            self._stop_worker()
            raise BagWriteError(f"bag path {str(self.path)!r}: cannot create: {error}") from None
        self._connections: dict[str, Connection] = {}
        self._counts: dict[str, int] = {}
        self._last_ns: dict[str, int] = {}
        self._closed = False

    def _call(self, function: Any, *args: Any, **kwargs: Any) -> Any:
        if self._worker is None:
            return function(*args, **kwargs)
        return self._worker.submit(function, *args, **kwargs).result()

    def _stop_worker(self) -> None:
        if self._worker is not None:
            self._worker.shutdown(wait=True)

    # -- registration and writing ------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, offered_qos: Sequence[Any] = ()) -> None:
        """Register ``topic`` with ``type_name``; again with the same type is a no-op."""
        if not topic or not topic.startswith("/"):
            raise BagWriteError(f"topic {topic!r}: expected an absolute name starting with '/'")
        name = normalize_type_name(type_name)
        profiles = [to_rosbags_qos(p) for p in offered_qos]
        with self._lock:
            self._check_open()
            known = self._connections.get(topic)
            if known is not None:
                if known.msgtype != name:
                    raise BagWriteError(f"topic {topic!r}: registered as {known.msgtype}, not {name}")
                return
            msgdef, digest = self._describer.describe(name)
            try:
                connection = self._call(self._writer.add_connection, topic, name, msgdef=msgdef, rihs01=digest,
                                                         serialization_format="cdr",
                                                         offered_qos_profiles=profiles)
            except WriterError as error:
                raise BagWriteError(f"topic {topic!r}: {error}") from None
            self._connections[topic] = connection
            self._counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        with self._lock:
            return topic in self._connections

    def write(self, topic: str, data: bytes | bytearray | memoryview, t_ns: int) -> None:
        """Append one serialized message of a registered ``topic`` at time ``t_ns`` [ns]."""
        if isinstance(t_ns, bool) or not isinstance(t_ns, int) or t_ns < 0:
            raise BagWriteError(f"timestamp {t_ns!r}: expected a non-negative integer [ns]")
        with self._lock:
            self._check_open()
            connection = self._connections.get(topic)
            if connection is None:
                raise BagWriteError(f"topic {topic!r}: not registered (call add_topic first)")
            self._call(self._writer.write, connection, t_ns, bytes(data))
            self._counts[topic] += 1
            self._last_ns[topic] = t_ns

    # -- state -------------------------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        with self._lock:
            return dict(self._counts)

    @property
    def closed(self) -> bool:
        return self._closed

    def storage_file(self) -> Path:
        return self.path / f"{self.path.name}{STORAGE_SUFFIX[self.storage]}"

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f"bag {str(self.path)!r} is closed")

    def close(self) -> Path:
        """Finish the bag (index, statistics, metadata.yaml); idempotent. Returns the bag path."""
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
            if not any(self._counts.values()):
                # rosbags would report the "no message yet" sentinel as the starting time.
                self._writer.min_timestamp = 0
                storage = self._writer.storage
                if storage is not None and hasattr(storage, "message_start_time"):
                    storage.message_start_time = 0
            try:
                self._call(self._writer.close)
            finally:
                self._stop_worker()
            return self.path

    def abort(self) -> None:
        """Stop without finishing: the directory stays without metadata.yaml (incomplete)."""
        with self._lock:
            if not self._closed:
                self._closed = True
                try:
                    self._call(self._writer.abort)
                finally:
                    self._stop_worker()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
