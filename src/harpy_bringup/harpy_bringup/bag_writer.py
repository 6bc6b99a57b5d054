"""A rosbag2-compatible MCAP bag writer (pure Python, no rclpy).

A bag is a directory holding ``metadata.yaml`` (rosbag2 bag format version 9, as ROS 2 Jazzy writes
it) and one MCAP file ``<bagname>_0.mcap`` with the rosbag2 conventions:

- header profile ``ros2``;
- one schema per message type, encoding ``ros2msg``, data = the type's ``.msg`` text followed, for
  every (transitive) dependency, by a line of 80 ``=``, a line ``MSG: pkg/msg/Type`` and that type's
  ``.msg`` text (read from the installed ``share/<pkg>/msg`` folders);
- one channel per topic, message encoding ``cdr``, channel metadata ``offered_qos_profiles`` (the
  publishers' QoS as YAML text) and ``topic_type_hash`` (the ``RIHS01_...`` type description hash
  rosidl generated for the type);
- messages are raw CDR bytes with log and publish times in nanoseconds.

Crash safety: messages are collected in compressed chunks; a finished chunk goes straight to the
operating system (no user-space buffering), so a process killed with SIGKILL loses at most the chunk
in progress. ``metadata.yaml`` is written at open, whenever a topic is added or :meth:`flush` is
called, and at close (atomically, by rename), so a killed writer still leaves a bag that lists its
topics.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml
from mcap.writer import CompressionType, Writer

BAG_FORMAT_VERSION = 9
"""rosbag2 metadata version written (ROS 2 Jazzy)."""

ROS_DISTRO = 'jazzy'
STORAGE_IDENTIFIER = 'mcap'
SERIALIZATION_FORMAT = 'cdr'
SCHEMA_ENCODING = 'ros2msg'
PROFILE = 'ros2'
METADATA_FILE = 'metadata.yaml'
DEFINITION_SEPARATOR = '=' * 80

_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
"""libyaml's dumper when PyYAML has it: metadata.yaml is rewritten while recording (about 10x faster
than the pure-Python dumper)."""

COMPRESSIONS: dict[str, CompressionType] = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}

DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed bytes per chunk. At the graph's data rate (a few hundred kB/s of sim time) a chunk
holds well under a second of data, which bounds what a SIGKILL can lose."""

DURATION_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
"""RMW_DURATION_INFINITE as rosbag2 stores it (what Fast DDS reports for an unset deadline)."""

_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'})
_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')
_FIELD_TYPE = re.compile(r'^\s*([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+\S')

try:
    _MCAP_VERSION = version('mcap')
except PackageNotFoundError:
    _MCAP_VERSION = 'unknown'
LIBRARY = f'harpy_bringup.bag_writer (mcap-python {_MCAP_VERSION})'


class BagError(Exception):
    """A bag cannot be written or read: the message says what and where."""


# ------------------------------------------------------------------ message definitions and hashes

def normalize_type_name(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``; BagError when it is neither."""
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise BagError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    return f'{match.group(1)}/msg/{match.group(2)}'


def _share_dir(package: str) -> Path:
    """The installed ``share/<package>`` folder (ament index, else this interpreter's prefix)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except (ImportError, LookupError, OSError, ValueError):
        pass
    for prefix in (sys.prefix, sys.base_prefix):
        candidate = Path(prefix) / 'share' / package
        if candidate.is_dir():
            return candidate
    raise BagError(f'package {package!r} is not installed (no share/{package} folder found)')


def _msg_file(type_name: str, suffix: str) -> Path:
    package, _, name = normalize_type_name(type_name).split('/')
    path = _share_dir(package) / 'msg' / f'{name}{suffix}'
    if not path.is_file():
        raise BagError(f'no installed definition for {type_name}: {path} does not exist')
    return path


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    return _msg_file(type_name, '.msg').read_text()


def _dependencies(type_name: str, text: str) -> list[str]:
    """Complex field types of a .msg text, normalised and sorted (as rosbag2's definition cache)."""
    package = normalize_type_name(type_name).split('/')[0]
    found = set()
    for line in text.splitlines():
        match = _FIELD_TYPE.match(line.split('#', 1)[0])
        if match is None or match.group(1) in _PRIMITIVES:
            continue
        field_type = match.group(1)
        found.add(normalize_type_name(field_type if '/' in field_type else f'{package}/{field_type}'))
    return sorted(found)


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` schema text of ``type_name``: its .msg text, then every dependency once
    (depth first), each introduced by 80 '=' and ``MSG: pkg/msg/Type``."""
    root = normalize_type_name(type_name)
    seen = {root}

    def append(name: str) -> str:
        text = _msg_text(name)
        result = text
        for dependency in _dependencies(name, text):
            if dependency not in seen:
                seen.add(dependency)
                result += f'\n{DEFINITION_SEPARATOR}\nMSG: {dependency}\n' + append(dependency)
        return result

    return append(root)


@lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash rosidl generated for ``type_name`` (from the
    ``.json`` type description installed beside the ``.msg`` file)."""
    full = normalize_type_name(type_name)
    path = _msg_file(full, '.json')
    try:
        hashes = json.loads(path.read_text())['type_hashes']
        return next(item['hash_string'] for item in hashes if item['type_name'] == full)
    except (ValueError, KeyError, StopIteration) as error:
        raise BagError(f'{path}: no type hash for {full} ({error})') from error


# ------------------------------------------------------------------ QoS in rosbag2's YAML form

def qos_profile_dict(history: str, depth: int, reliability: str, durability: str,
                     deadline: Mapping[str, int] | None = None,
                     lifespan: Mapping[str, int] | None = None,
                     liveliness: str = 'automatic',
                     liveliness_lease_duration: Mapping[str, int] | None = None,
                     avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 (version 9) stores it: policies as lower-case names
    (``keep_last``, ``reliable``, ``transient_local``...), durations as ``{sec, nsec}`` (None means
    infinite)."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(deadline or DURATION_INFINITE),
        'lifespan': dict(lifespan or DURATION_INFINITE),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or DURATION_INFINITE),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The YAML text of a list of QoS profiles (MCAP channel metadata ``offered_qos_profiles``)."""
    if not profiles:
        return ''
    return yaml.dump([dict(profile) for profile in profiles], Dumper=_YAML_DUMPER, sort_keys=False,
                     default_flow_style=False).rstrip('\n')


# ------------------------------------------------------------------ the writer

class _DurableSink:
    """Write-only unbuffered file: every write goes to the OS at once, so records the MCAP writer has
    finished survive a SIGKILL of this process (the kernel keeps them)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._position = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _TopicEntry:
    name: str
    type_name: str
    offered_qos_profiles: list[dict[str, Any]]
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class _Times:
    first_ns: int | None = None
    last_ns: int | None = None


class BagWriter:
    """Writes one rosbag2 MCAP bag directory. Use as a context manager or call :meth:`close`.

    ``compression`` is ``zstd``, ``lz4`` or ``none`` (MCAP chunk compression); ``chunk_size`` is the
    uncompressed size in bytes at which a chunk is finished and written.
    """

    def __init__(self, path: str | os.PathLike[str], *, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 custom_data: Mapping[str, str] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f'compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}')
        if chunk_size < 1024:
            raise BagError(f'chunk_size must be at least 1024 bytes, got {chunk_size}')
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'{self.path} exists and is not an empty directory; not overwriting')
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise BagError(f'cannot create bag directory {self.path}: {error}') from error
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self.compression = compression
        self.custom_data = dict(custom_data or {})
        self._topics: dict[str, _TopicEntry] = {}
        self._schemas: dict[str, int] = {}
        self._times = _Times()
        self._closed = False
        self._sink = _DurableSink(self.mcap_path)
        self._writer = Writer(self._sink, chunk_size=chunk_size,
                              compression=COMPRESSIONS[compression], enable_crcs=True)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._write_metadata()

    # ---------------------------------------------------------------- topics and messages

    @property
    def topics(self) -> tuple[str, ...]:
        """Names of the topics added so far."""
        return tuple(self._topics)

    @property
    def message_count(self) -> int:
        """Messages written so far (all topics)."""
        return sum(entry.count for entry in self._topics.values())

    def count(self, topic: str) -> int:
        """Messages written so far on ``topic``."""
        return self._topics[topic].count

    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: Sequence[Mapping[str, Any]] = (),
                  type_hash: str | None = None) -> None:
        """Add a topic (once). The schema comes from the installed .msg files of ``type_name``;
        ``type_hash`` defaults to the installed type description hash."""
        self._check_open()
        full_type = normalize_type_name(type_name)
        if name in self._topics:
            if self._topics[name].type_name != full_type:
                raise BagError(f'topic {name} already added with type {self._topics[name].type_name}')
            return
        schema_id = self._schemas.get(full_type)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=full_type, encoding=SCHEMA_ENCODING,
                data=message_definition(full_type).encode())
            self._schemas[full_type] = schema_id
        profiles = [dict(profile) for profile in offered_qos_profiles]
        digest = type_hash or type_description_hash(full_type)
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=SERIALIZATION_FORMAT, schema_id=schema_id,
            metadata={'offered_qos_profiles': qos_profiles_yaml(profiles), 'topic_type_hash': digest})
        self._topics[name] = _TopicEntry(name, full_type, profiles, digest, channel_id)
        self._write_metadata()

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one raw CDR message on ``topic`` (added before) at ``log_time_ns``."""
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'topic {topic} was not added to the bag')
        self._check_open()
        self._writer.add_message(channel_id=entry.channel_id, log_time=log_time_ns, data=data,
                                 publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=entry.count)
        entry.count += 1
        times = self._times
        if times.first_ns is None or log_time_ns < times.first_ns:
            times.first_ns = log_time_ns
        if times.last_ns is None or log_time_ns > times.last_ns:
            times.last_ns = log_time_ns

    def flush(self) -> None:
        """Finish the chunk in progress (written at once) and rewrite metadata.yaml to match."""
        self._check_open()
        self._writer.flush()
        self._write_metadata()

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and write the final metadata.yaml. Idempotent."""
        if self._closed:
            return
        try:
            self._writer.add_metadata('rosbag2', {'serialized_metadata': self._metadata_yaml()})
            self._writer.finish()
        finally:
            self._sink.close()
            self._closed = True
        self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    # ---------------------------------------------------------------- metadata.yaml

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` content for what has been written so far."""
        start = self._times.first_ns or 0
        duration = (self._times.last_ns - start) if self._times.last_ns is not None else 0
        count = self.message_count
        return {
            'version': BAG_FORMAT_VERSION,
            'storage_identifier': STORAGE_IDENTIFIER,
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': entry.name,
                        'type': entry.type_name,
                        'serialization_format': SERIALIZATION_FORMAT,
                        'offered_qos_profiles': entry.offered_qos_profiles,
                        'type_description_hash': entry.type_hash,
                    },
                    'message_count': entry.count,
                }
                for entry in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.mcap_path.name],
            'files': [{
                'path': self.mcap_path.name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': count,
            }],
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def _metadata_yaml(self) -> str:
        return yaml.dump({'rosbag2_bagfile_information': self.metadata()}, Dumper=_YAML_DUMPER,
                         sort_keys=False, default_flow_style=False)

    def _write_metadata(self) -> None:
        target = self.path / METADATA_FILE
        temporary = target.with_name(METADATA_FILE + '.tmp')
        temporary.write_text(self._metadata_yaml())
        os.replace(temporary, target)
