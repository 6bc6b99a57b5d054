"""Reading, summarising and plotting rosbag2 bags (pure Python, no rclpy).

:func:`read_bag` reads a rosbag2 bag directory in MCAP or sqlite3 storage, whoever recorded it
(``ros2 bag record`` on Humble or Jazzy, rosbags' Writer, or :class:`~harpy_bringup.bag_writer.BagWriter`),
through the ``rosbags`` reader; messages decode with the bag's own message definitions, or with
rosbags' ROS 2 Jazzy types where a bag carries none. A topic whose type cannot be decoded is
still listed with its count; only reading its messages as values raises :class:`BagError`.

One case needs more than rosbags: an MCAP bag whose recorder was killed has no footer and no
index, which rosbags (like rosbag2) refuses. Such a file is read with ``mcap``'s stream reader,
record by record, up to the first record that is cut off or fails its CRC, so the bag reads up to
its last complete chunk and is flagged ``complete=False``. Anything that is not a readable bag
raises :class:`BagError` with one clear line.

:func:`bag_info` / :func:`format_bag_info` give the summary ``harpy bag info`` prints;
:func:`plot_bag` writes the paper's figures as PNG files (``harpy bag plot``).

Times: message times are the bag's log times (the recorder's clock: sim time in the graph).
rosbag2 storages keep no publish time except MCAP's, and rosbags does not return it: messages read
through rosbags carry their log time as ``publish_time_ns`` (the stream reader keeps the MCAP
publish time). Time series use the header stamp where the message has one, else the log time;
plots show sim-time stamps as they are and wall-clock stamps as seconds from the first sample drawn.

:func:`recover_bag` copies the readable part of a damaged bag into a complete one that rosbag2
readers (which need the MCAP footer) open.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

from harpy_bringup.bag_writer import METADATA_FILE, BagError
from harpy_msgs_py import topic_names
from harpy_msgs_py.names import JOINT_NAMES

__all__ = [
    'BagError', 'BagMessage', 'TopicInfo', 'BagInfo', 'Bag', 'read_bag', 'bag_info',
    'format_bag_info', 'recover_bag', 'decode_messages', 'decode_first', 'OdometrySeries',
    'VectorSeries', 'JointSeries', 'odometry_series', 'vector_series', 'joint_effort_series',
    'quaternion_to_rpy', 'control_effort_bounds', 'plot_bag', 'STORAGES', 'PLOTTED_TYPES',
]

LOG = logging.getLogger(__name__)

STORAGES = ('mcap', 'sqlite3')
"""rosbag2 storage plugins whose bags harpy reads."""

_DAMAGED = (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError, RuntimeError,
            zstandard.ZstdError, MemoryError)
"""What parsing the cut-off or corrupted tail of an MCAP file can raise (RuntimeError: lz4)."""

_ROSBAGS_FAILED = (ReaderError, OSError, KeyError, ValueError, AssertionError, struct.error,
                   zstandard.ZstdError, RuntimeError)
"""What rosbags raises on a bag it cannot read (AssertionError: some malformed MCAP records)."""

_DEFINITION_SEPARATOR = '=' * 80 + '\n'


# ------------------------------------------------------------------ reading

@dataclass(frozen=True)
class BagMessage:
    """One recorded message: raw CDR bytes and its times, ns."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag. ``count`` is what was read from the bag's data; ``declared_count`` what
    metadata.yaml lists (they differ in a bag whose recorder was killed)."""

    name: str
    type: str
    count: int
    declared_count: int
    first_ns: int | None
    last_ns: int | None

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate over the topic's own time span, Hz (None with fewer than 2 messages)."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag directory."""

    path: Path
    version: int
    storage: str
    files: tuple[str, ...]
    compression: str
    topics: tuple[TopicInfo, ...]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    complete: bool
    problem: str | None
    """Why the bag is incomplete (None when complete)."""

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message, s."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def topic(self, name: str) -> TopicInfo | None:
        """The topic called ``name``, or None."""
        return next((topic for topic in self.topics if topic.name == name), None)


@dataclass
class Bag:
    """A bag read into memory: its summary, messages per topic (in log-time order for complete
    bags, file order for a damaged MCAP file) and message definitions."""

    info: BagInfo
    messages: dict[str, list[BagMessage]]
    schemas: dict[str, Schema]
    """The bag's message definition per topic, as an MCAP schema record (encoding ``ros2msg`` or
    ``ros2idl``; ``name`` the type). Topics whose bag carries no definition have none here."""
    channels: dict[str, Channel] = field(default_factory=dict)
    """Channel record per topic (message encoding, offered QoS and type hash metadata)."""
    _typestores: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def complete(self) -> bool:
        return self.info.complete

    def count(self, topic: str) -> int:
        """Messages read on ``topic``."""
        return len(self.messages.get(topic, ()))

    def type_of(self, topic: str) -> str | None:
        """The message type of ``topic`` (``pkg/msg/Type``), or None when the bag has no such topic."""
        found = self.info.topic(topic)
        return found.type if found is not None else None

    def can_decode(self, topic: str) -> bool:
        """Whether the messages of ``topic`` can be decoded (a definition in the bag, or a known
        ROS 2 Jazzy type)."""
        return _typestore_for(self, topic) is not None


def _load_metadata(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise BagError(f'{path}: no such directory')
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory (a bag is a directory with {METADATA_FILE})')
    metadata_path = path / METADATA_FILE
    if not metadata_path.is_file():
        storage_files = sorted(p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
        hint = (f'; it holds {", ".join(storage_files)}: a recorder stopped before writing '
                f'{METADATA_FILE}? `ros2 bag reindex {path}` rebuilds it' if storage_files else '')
        raise BagError(f'{path}: not a bag directory (no {METADATA_FILE}{hint})')
    try:
        document = yaml.safe_load(metadata_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise BagError(f'{metadata_path}: unreadable: {error}') from error
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{metadata_path}: no rosbag2_bagfile_information mapping')
    storage = info.get('storage_identifier')
    if storage not in STORAGES:
        raise BagError(f'{metadata_path}: storage {storage!r} is not supported (harpy reads '
                       f'{" and ".join(STORAGES)})')
    files = info.get('relative_file_paths')
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise BagError(f'{metadata_path}: relative_file_paths must list the bag files')
    topics = info.get('topics_with_message_count') or []
    if not isinstance(topics, list):
        raise BagError(f'{metadata_path}: topics_with_message_count must be a list')
    return info


@dataclass(frozen=True)
class _Declared:
    """A topic as metadata.yaml lists it."""

    type: str
    count: int
    offered_qos: str
    """The offered QoS profiles as YAML text (version 9 stores a list, older versions a string)."""
    type_hash: str


def _declared_topics(metadata: Mapping[str, Any]) -> dict[str, _Declared]:
    declared: dict[str, _Declared] = {}
    for entry in metadata.get('topics_with_message_count') or []:
        try:
            topic = entry['topic_metadata']
            offered = topic.get('offered_qos_profiles') or ''
            declared[str(topic['name'])] = _Declared(
                str(topic['type']), int(entry.get('message_count', 0)),
                offered if isinstance(offered, str) else yaml.safe_dump(offered, sort_keys=False),
                str(topic.get('type_description_hash') or ''))
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise BagError(f'metadata.yaml: bad topic entry {entry!r}: {error}') from error
    return declared


@dataclass
class _Scan:
    """What reading a bag's files gave, keyed by channel (MCAP) or connection (rosbags) id."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first: dict[int, int] = field(default_factory=dict)
    last: dict[int, int] = field(default_factory=dict)
    compressions: set[str] = field(default_factory=set)
    messages: dict[int, list[BagMessage]] = field(default_factory=dict)
    problem: str | None = None

    def take(self, key: int, topic: str, log_time_ns: int, publish_time_ns: int, data: bytes,
             keep: Callable[[str], bool] | None) -> None:
        """Count one message of channel ``key``; keep its bytes when ``keep(topic)``."""
        self.counts[key] = self.counts.get(key, 0) + 1
        self.first[key] = min(self.first.get(key, log_time_ns), log_time_ns)
        self.last[key] = max(self.last.get(key, log_time_ns), log_time_ns)
        if keep is not None and keep(topic):
            self.messages.setdefault(key, []).append(BagMessage(topic, log_time_ns, publish_time_ns,
                                                                bytes(data)))


def _scan_with_rosbags(bag_dir: Path, storage: str, files: Sequence[Path],
                       declared: Mapping[str, _Declared], keep: Callable[[str], bool] | None) -> _Scan:
    """Read a complete bag (either storage) with rosbags' rosbag2 reader."""
    scan = _Scan()
    with Reader(bag_dir) as reader:
        for connection in reader.connections:
            schema_id = 0
            if connection.msgdef.format != MessageDefinitionFormat.NONE and connection.msgdef.data:
                schema_id = connection.id
                encoding = 'ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG else 'ros2idl'
                scan.schemas[schema_id] = Schema(id=schema_id, name=connection.msgtype, encoding=encoding,
                                                 data=connection.msgdef.data.encode())
            entry = declared.get(connection.topic)
            scan.channels[connection.id] = Channel(
                id=connection.id, schema_id=schema_id, topic=connection.topic, message_encoding='cdr',
                metadata={'offered_qos_profiles': entry.offered_qos if entry else '',
                          'topic_type_hash': connection.digest or (entry.type_hash if entry else '')})
        for connection, log_time_ns, data in reader.messages():
            scan.take(connection.id, connection.topic, log_time_ns, log_time_ns, data, keep)
        if reader.compression_mode:
            scan.compressions.add(f'{reader.compression_format} per {reader.compression_mode}')
    if storage == 'mcap':
        for path in files:
            with path.open('rb') as stream:
                summary = make_reader(stream).get_summary()
            scan.compressions.update(index.compression or 'none'
                                     for index in (summary.chunk_indexes if summary else ()))
    return scan


def _scan_mcap_stream(path: Path, scan: _Scan, keep: Callable[[str], bool] | None) -> None:
    """Read one MCAP file record by record into ``scan``; stop (and note why) at the first
    damaged record."""
    size = path.stat().st_size
    if size == 0:
        raise BagError(f'{path}: empty file, not an MCAP file')

    def add(record: Any) -> None:
        if isinstance(record, Schema):
            scan.schemas[record.id] = record
        elif isinstance(record, Channel):
            scan.channels[record.id] = record
        elif isinstance(record, Message):
            channel = scan.channels.get(record.channel_id)
            if channel is None:
                raise McapError(f'message on unknown channel {record.channel_id}')
            scan.take(record.channel_id, channel.topic, record.log_time, record.publish_time,
                      record.data, keep)

    with path.open('rb') as stream:
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=size)
        records = iter(reader.records)
        try:
            first = next(records)
        except _DAMAGED as error:
            raise BagError(f'{path}: not an MCAP file ({error or type(error).__name__})') from error
        if not isinstance(first, Header):
            raise BagError(f'{path}: not an MCAP file (no header record)')
        try:
            for record in records:
                if isinstance(record, Chunk):
                    chunk_records = breakup_chunk(record, validate_crc=True)
                    scan.compressions.add(record.compression or 'none')
                    for item in chunk_records:
                        add(item)
                elif isinstance(record, Footer):
                    return
                else:
                    add(record)
        except _DAMAGED as error:
            if stream.tell() >= size:
                scan.problem = (f'{path.name} ends without an MCAP footer (its writer was stopped '
                                'before closing it); read up to the last complete chunk')
            else:
                scan.problem = (f'{path.name} is cut off or damaged near byte {stream.tell()} of '
                                f'{size} ({type(error).__name__}); read up to the last complete chunk')
            return
    scan.problem = f'{path.name} ends without an MCAP footer; read up to the last complete chunk'


def _read(path: str | Path, keep: Callable[[str], bool] | None) -> tuple[BagInfo, _Scan]:
    bag_dir = Path(path)
    metadata = _load_metadata(bag_dir)
    declared = _declared_topics(metadata)
    storage = metadata['storage_identifier']
    files = [bag_dir / Path(name).name for name in metadata['relative_file_paths']]
    for file in files:
        if not file.is_file():
            raise BagError(f'{file}: bag file is missing')
    try:
        scan = _scan_with_rosbags(bag_dir, storage, files, declared, keep)
    except _ROSBAGS_FAILED as error:
        if storage != 'mcap':
            raise BagError(f'{bag_dir}: the {storage} bag cannot be read: {error}') from error
        # A recorder killed before closing its MCAP file leaves no footer or index: read the
        # file as a stream, up to its last complete chunk.
        LOG.info('%s: rosbags cannot read it (%s); reading the MCAP files as a stream', bag_dir, error)
        scan = _Scan()
        for file in files:
            _scan_mcap_stream(file, scan, keep)
            if scan.problem:
                break
    by_topic: dict[str, TopicInfo] = {}
    for key, channel in scan.channels.items():
        schema = scan.schemas.get(channel.schema_id)
        entry = declared.get(channel.topic)
        type_name = schema.name if schema is not None else (entry.type if entry else '?')
        by_topic[channel.topic] = TopicInfo(
            name=channel.topic, type=type_name, count=scan.counts.get(key, 0),
            declared_count=entry.count if entry else 0,
            first_ns=scan.first.get(key), last_ns=scan.last.get(key))
    for name, entry in declared.items():
        if name not in by_topic:
            by_topic[name] = TopicInfo(name, entry.type, 0, entry.count, None, None)
    firsts = [t.first_ns for t in by_topic.values() if t.first_ns is not None]
    lasts = [t.last_ns for t in by_topic.values() if t.last_ns is not None]
    info = BagInfo(
        path=bag_dir, version=int(metadata.get('version', 0)), storage=storage,
        files=tuple(str(name) for name in metadata['relative_file_paths']),
        compression=', '.join(sorted(scan.compressions)) or 'none',
        topics=tuple(sorted(by_topic.values(), key=lambda t: t.name)),
        message_count=sum(t.count for t in by_topic.values()),
        start_ns=min(firsts) if firsts else None, end_ns=max(lasts) if lasts else None,
        complete=scan.problem is None, problem=scan.problem)
    return info, scan


def bag_info(path: str | Path) -> BagInfo:
    """Summary of the bag directory ``path`` (topics, types, counts, rates, duration, complete)."""
    info, _ = _read(path, keep=None)
    return info


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Bag:
    """Read the bag directory ``path`` (only ``topics`` when given) into memory."""
    wanted = None if topics is None else frozenset(topics)
    info, scan = _read(path, keep=(lambda name: True) if wanted is None else wanted.__contains__)
    messages = {scan.channels[key].topic: items for key, items in scan.messages.items()}
    schemas = {channel.topic: scan.schemas[channel.schema_id] for channel in scan.channels.values()
               if channel.schema_id in scan.schemas}
    channels = {channel.topic: channel for channel in scan.channels.values()}
    return Bag(info=info, messages=messages, schemas=schemas, channels=channels)


def recover_bag(path: str | Path, output: str | Path) -> BagInfo:
    """Copy what is readable of the bag at ``path`` (e.g. one whose recorder was killed) into a new,
    complete MCAP bag at ``output`` that any rosbag2 reader opens; return the new bag's summary.

    Messages keep their times and bytes and are written in log-time order; topics keep their
    offered QoS and type hash from the channel metadata.
    """
    from harpy_bringup.bag_writer import BagWriter
    source = read_bag(path)
    records = sorted((record for items in source.messages.values() for record in items),
                     key=lambda record: record.log_time_ns)
    with BagWriter(output, custom_data={'recovered_from': str(Path(path))}) as writer:
        for topic in source.info.topics:
            channel = source.channels.get(topic.name)
            metadata = channel.metadata if channel is not None else {}
            try:
                offered = yaml.safe_load(metadata.get('offered_qos_profiles', '')) or []
            except yaml.YAMLError:
                offered = []
            writer.add_topic(topic.name, topic.type, offered,
                             type_hash=metadata.get('topic_type_hash') or None)
        for record in records:
            writer.write(record.topic, record.data, record.log_time_ns, record.publish_time_ns)
    return bag_info(output)


def format_bag_info(info: BagInfo) -> str:
    """The text ``harpy bag info`` prints: a header, one table row per topic, and which topics
    harpy's plots use (the others are listed only)."""
    if info.complete:
        state = 'complete'
    else:
        state = f'INCOMPLETE (recorder did not close the bag): {info.problem}'
    start = f'{info.start_ns * 1e-9:.3f} s' if info.start_ns is not None else '-'
    end = f'{info.end_ns * 1e-9:.3f} s' if info.end_ns is not None else '-'
    where = '(MCAP chunks)' if info.storage == 'mcap' else '(rosbag2 file/message compression)'
    lines = [
        f'bag:         {info.path}',
        f'state:       {state}',
        f'storage:     {info.storage} (rosbag2 version {info.version}), files: {", ".join(info.files)}',
        f'compression: {info.compression} {where}',
        f'duration:    {info.duration_s:.3f} s (first {start}, last {end})',
        f'messages:    {info.message_count}',
        '',
    ]
    name_width = max([len('topic')] + [len(t.name) for t in info.topics])
    type_width = max([len('type')] + [len(t.type) for t in info.topics])
    lines.append(f'{"topic":<{name_width}}  {"type":<{type_width}}  {"count":>8}  {"rate Hz":>9}')
    lines.append(f'{"-" * name_width}  {"-" * type_width}  {"-" * 8}  {"-" * 9}')
    for topic in info.topics:
        rate = f'{topic.rate_hz:9.1f}' if topic.rate_hz is not None else f'{"-":>9}'
        lines.append(f'{topic.name:<{name_width}}  {topic.type:<{type_width}}  {topic.count:>8}  {rate}')
    plotted = [t.name for t in info.topics if PLOTTED_TYPES.get(t.name) == t.type and t.count]
    lines.append('')
    lines.append(f'plotted by harpy bag plot: {", ".join(plotted) or "none"}; other topics are listed only')
    return '\n'.join(lines)


# ------------------------------------------------------------------ decoding to time series

_JAZZY_TYPES: list[Any] = []
"""rosbags' ROS 2 Jazzy typestore, built on first use (for bags without message definitions)."""


def _jazzy_typestore() -> Any:
    if not _JAZZY_TYPES:
        _JAZZY_TYPES.append(get_typestore(Stores.ROS2_JAZZY))
    return _JAZZY_TYPES[0]


def _types_of(schema: Schema) -> dict[str, Any]:
    """Parse trees of a schema's ``ros2msg`` or ``ros2idl`` definition (with its dependencies)."""
    text = schema.data.decode()
    if schema.encoding == 'ros2msg':
        return get_types_from_msg(text, schema.name)
    types: dict[str, Any] = {}
    parts = text.split(_DEFINITION_SEPARATOR)[1:] if text.startswith(f'{_DEFINITION_SEPARATOR}IDL: ') else [text]
    for part in parts:
        types.update(get_types_from_idl(part.split('\n', 1)[1] if part.startswith('IDL: ') else part))
    return types


def _typestore_for(bag: Bag, topic: str) -> Any | None:
    """A typestore that decodes ``topic``: one built from the bag's own definition of its type,
    else rosbags' Jazzy types when they know it, else None."""
    type_name = bag.type_of(topic)
    if type_name is None:
        return None
    if topic not in bag._typestores:
        store = None
        schema = bag.schemas.get(topic)
        if schema is not None:
            try:
                store = get_typestore(Stores.EMPTY)
                store.register(_types_of(schema))
            except (TypesysError, UnicodeDecodeError, ValueError) as error:
                LOG.info('%s: topic %s: unusable message definition (%s); trying the Jazzy types',
                         bag.info.path, topic, error)
                store = None
        if store is None and type_name in _jazzy_typestore().fielddefs:
            store = _jazzy_typestore()
        bag._typestores[topic] = store
    return bag._typestores[topic]


def _decoder(bag: Bag, topic: str) -> Callable[[BagMessage], Any]:
    store = _typestore_for(bag, topic)
    type_name = bag.type_of(topic)
    if store is None:
        raise BagError(f'{bag.info.path}: topic {topic}: type {type_name or "unknown"} cannot be decoded '
                       '(no definition in the bag, and not a ROS 2 Jazzy type)')

    def decode_record(record: BagMessage) -> Any:
        try:
            return store.deserialize_cdr(record.data, type_name)
        except (SerdeError, *_DAMAGED, IndexError, KeyError) as error:
            raise BagError(f'{bag.info.path}: topic {topic}: message at {record.log_time_ns} ns '
                           f'does not decode as {type_name}: {error}') from error

    return decode_record


def decode_messages(bag: Bag, topic: str) -> list[tuple[BagMessage, Any]]:
    """(record, decoded message) for every message on ``topic``; BagError when its type cannot be
    decoded."""
    decode = _decoder(bag, topic)
    return [(record, decode(record)) for record in bag.messages.get(topic, ())]


def decode_first(bag: Bag, topic: str) -> tuple[BagMessage, Any]:
    """(record, decoded message) of the first message on ``topic``; BagError when there is none."""
    records = bag.messages.get(topic)
    if not records:
        raise BagError(f'{bag.info.path}: no messages on {topic}')
    return records[0], _decoder(bag, topic)(records[0])


def _stamp_ns(record: BagMessage, message: Any) -> int:
    header = getattr(message, 'header', None)
    if header is not None:
        return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return record.log_time_ns


def quaternion_to_rpy(quaternions_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) -> (N, 3) roll, pitch, yaw (Z-Y-X Euler angles), rad."""
    q = np.atleast_2d(np.asarray(quaternions_xyzw, dtype=float))
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


@dataclass(frozen=True)
class OdometrySeries:
    """nav_msgs/Odometry as arrays: stamps ns (N,), position m (N, 3), twist.linear m/s (N, 3),
    roll/pitch/yaw rad (N, 3)."""

    stamp_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    rpy: np.ndarray


@dataclass(frozen=True)
class VectorSeries:
    """Stamped 3-vectors (Vector3Stamped, PointStamped, PoseStamped position): stamps ns (N,),
    values (N, 3)."""

    stamp_ns: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class JointSeries:
    """sensor_msgs/JointState efforts in JOINT_NAMES order: stamps ns (N,), effort N m (N, 6);
    NaN where a message lacks a joint."""

    stamp_ns: np.ndarray
    effort: np.ndarray


def odometry_series(bag: Bag, topic: str) -> OdometrySeries:
    """The odometry on ``topic`` as arrays."""
    rows = decode_messages(bag, topic)
    stamps = np.array([_stamp_ns(r, m) for r, m in rows], dtype=np.int64)
    position = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
                         for _, m in rows], dtype=float).reshape(-1, 3)
    velocity = np.array([[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z]
                         for _, m in rows], dtype=float).reshape(-1, 3)
    quats = np.array([[m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                       m.pose.pose.orientation.z, m.pose.pose.orientation.w]
                      for _, m in rows], dtype=float).reshape(-1, 4)
    return OdometrySeries(stamps, position, velocity, quaternion_to_rpy(quats).reshape(-1, 3))


def _vector_of(message: Any) -> tuple[float, float, float]:
    for path in ('vector', 'point', 'pose.position'):
        value = message
        for part in path.split('.'):
            value = getattr(value, part, None)
        if value is not None:
            return float(value.x), float(value.y), float(value.z)
    raise BagError(f'{type(message).__name__} has no vector, point or pose.position')


def vector_series(bag: Bag, topic: str) -> VectorSeries:
    """Stamped vectors/points/pose positions on ``topic`` as arrays."""
    rows = decode_messages(bag, topic)
    stamps = np.array([_stamp_ns(r, m) for r, m in rows], dtype=np.int64)
    values = np.array([_vector_of(m) for _, m in rows], dtype=float).reshape(-1, 3)
    return VectorSeries(stamps, values)


def joint_effort_series(bag: Bag, topic: str) -> JointSeries:
    """Joint efforts on ``topic`` (JointState) in JOINT_NAMES order."""
    rows = decode_messages(bag, topic)
    effort = np.full((len(rows), len(JOINT_NAMES)), np.nan)
    index = {name: i for i, name in enumerate(JOINT_NAMES)}
    for row, (_, message) in enumerate(rows):
        for name, value in zip(message.name, message.effort):
            if name in index:
                effort[row, index[name]] = value
    stamps = np.array([_stamp_ns(r, m) for r, m in rows], dtype=np.int64)
    return JointSeries(stamps, effort)


# ------------------------------------------------------------------ control effort bounds

BOUND_KEYS = ('u_max', 'u_bound', 'u_limit', 'input_bound', 'control_effort_max')
"""Parameter names read as the QP's box bound on u (scalar = same for x and y, or [x, y])."""


def _bounds_from(value: Any) -> tuple[float, float] | None:
    values = value if isinstance(value, (list, tuple)) else [value]
    try:
        numbers = [float(v) for v in values]
    except (TypeError, ValueError):
        return None
    if len(numbers) == 1:
        numbers *= 2
    if len(numbers) < 2 or not all(math.isfinite(n) and n > 0 for n in numbers[:2]):
        return None
    return numbers[0], numbers[1]


def _bounds_in_mapping(values: Mapping[str, Any]) -> tuple[float, float] | None:
    for key in BOUND_KEYS:
        if key in values and (bounds := _bounds_from(values[key])):
            return bounds
        x, y = values.get(f'{key}_x'), values.get(f'{key}_y')
        if x is not None and y is not None and (bounds := _bounds_from([x, y])):
            return bounds
    return None


def control_effort_bounds(bag: Bag | None = None,
                          planner_config: Path | None = None) -> tuple[tuple[float, float] | None, str]:
    """The QP's box bounds (|u_x| <= bx, |u_y| <= by, m/s) and where they came from.

    First the bag's /diagnostics key-values named :data:`BOUND_KEYS` (each also as
    ``<key>_x``/``<key>_y``): what the recorded run used; else the planner's parameter file
    ``config/cp_planner_node.yaml`` (``harpy_cp_planner: ros__parameters:``, same keys);
    ``(None, reason)`` when neither has them.
    """
    if bag is not None and bag.type_of(DIAGNOSTICS) == PLOTTED_TYPES[DIAGNOSTICS] and bag.can_decode(DIAGNOSTICS):
        for _, message in reversed(decode_messages(bag, DIAGNOSTICS)):
            for status in message.status:
                values = {kv.key: kv.value for kv in status.values}
                if bounds := _bounds_in_mapping(values):
                    return bounds, f'{DIAGNOSTICS} ({status.name})'
    if planner_config is None:
        from harpy_msgs_py.model import config_dir
        planner_config = config_dir() / 'cp_planner_node.yaml'
    if planner_config.is_file():
        try:
            document = yaml.safe_load(planner_config.read_text()) or {}
            params = document.get('harpy_cp_planner', {}).get('ros__parameters', {})
        except (OSError, yaml.YAMLError, AttributeError) as error:
            LOG.info('cannot read %s: %s', planner_config, error)
            params = {}
        if isinstance(params, dict) and (bounds := _bounds_in_mapping(params)):
            return bounds, str(planner_config)
    return None, (f'no QP bound found ({", ".join(BOUND_KEYS)} in /diagnostics or in '
                  f'{planner_config}); bounds not drawn')


# ------------------------------------------------------------------ plots

GROUND_TRUTH = topic_names.GROUND_TRUTH.name
ESTIMATE = topic_names.STATE_ESTIMATE.name
COM = topic_names.COM_ESTIMATE.name
CONTROL_EFFORT = topic_names.CONTROL_EFFORT.name
JOINT_COMMANDS = topic_names.JOINT_COMMANDS.name
CAPTURE_POINT = topic_names.CAPTURE_POINT.name
FOOTSTEP = topic_names.FOOTSTEP.name
DIAGNOSTICS = topic_names.DIAGNOSTICS.name
PLOTTED_TYPES = {topic.name: topic.type_name for topic in (
    topic_names.STATE_ESTIMATE, topic_names.GROUND_TRUTH, topic_names.COM_ESTIMATE,
    topic_names.CONTROL_EFFORT, topic_names.JOINT_COMMANDS, topic_names.CAPTURE_POINT,
    topic_names.FOOTSTEP, topic_names.DIAGNOSTICS)}
"""The topics ``harpy bag plot`` reads and the type it reads each as (the topic contract's, from
:mod:`harpy_msgs_py.topic_names`). Topics of other names or types are listed by
``harpy bag info`` and left out of the plots."""
_PLOTTED = (ESTIMATE, GROUND_TRUTH, COM, CONTROL_EFFORT, JOINT_COMMANDS, CAPTURE_POINT, FOOTSTEP)
_WALL_CLOCK_NS = 10 ** 17
"""Stamps below this (about 3 years after the epoch) are sim time and are plotted as they are;
wall-clock stamps are plotted from the first sample."""
_AXES = ('x', 'y', 'z')
_COLORS = ('tab:blue', 'tab:orange', 'tab:green')


class _Figures:
    """Shared state of one plot_bag call: bag, time origin, output folder, skip notes."""

    def __init__(self, bag: Bag, out_dir: Path, skipped: list[str]) -> None:
        self.bag = bag
        self.out_dir = out_dir
        self.skipped = skipped
        self._odometry: dict[str, OdometrySeries] = {}
        starts = [_stamp_ns(*decode_first(bag, topic)) for topic in _PLOTTED if self.has(topic)]
        first = min(starts) if starts else 0
        self.sim_time = first < _WALL_CLOCK_NS
        self.origin_ns = 0 if self.sim_time else first
        self.time_label = 'time [s]' if self.sim_time else 'time since the first sample [s]'

    def odometry(self, topic: str) -> OdometrySeries:
        """Odometry series of ``topic``, decoded once per plot_bag call."""
        if topic not in self._odometry:
            self._odometry[topic] = odometry_series(self.bag, topic)
        return self._odometry[topic]

    def has(self, topic: str) -> bool:
        return self.why_not(topic) is None

    def why_not(self, *topics: str) -> str | None:
        """Why none of ``topics`` can be plotted (None when the first can): no messages, another
        type than harpy plots it as, or a type that cannot be decoded."""
        reasons = []
        for topic in topics:
            type_name = self.bag.type_of(topic)
            if self.bag.count(topic) == 0:
                reasons.append(f'the bag has no messages on {topic}')
            elif type_name != PLOTTED_TYPES[topic]:
                reasons.append(f'{topic} has type {type_name}, harpy plots it as {PLOTTED_TYPES[topic]}')
            elif not self.bag.can_decode(topic):
                reasons.append(f'{topic}: type {type_name} cannot be decoded (no definition in the bag)')
            else:
                return None
        return '; '.join(reasons)

    def seconds(self, stamps: np.ndarray) -> np.ndarray:
        return (stamps - self.origin_ns) * 1e-9

    def skip(self, figure: str, reason: str) -> None:
        note = f'{figure}: skipped, {reason}'
        self.skipped.append(note)
        LOG.info(note)

    def save(self, fig: Any, name: str) -> Path:
        path = self.out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        import matplotlib.pyplot as plt
        plt.close(fig)
        return path


def _plot_states(f: _Figures) -> Path | None:
    series = {label: f.odometry(topic)
              for label, topic in (('estimate', ESTIMATE), ('ground truth', GROUND_TRUTH))
              if f.has(topic)}
    if not series:
        f.skip('states', f.why_not(ESTIMATE, GROUND_TRUTH))
        return None
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    styles = {'estimate': '-', 'ground truth': '--'}
    for label, data in series.items():
        t = f.seconds(data.stamp_ns)
        for i, axis in enumerate(_AXES):
            axes[0].plot(t, data.position[:, i], styles[label], color=_COLORS[i], label=f'{axis} {label}')
            axes[1].plot(t, data.velocity[:, i], styles[label], color=_COLORS[i], label=f'{axis} {label}')
        for i, angle in enumerate(('roll', 'pitch', 'yaw')):
            axes[2].plot(t, np.degrees(data.rpy[:, i]), styles[label], color=_COLORS[i],
                         label=f'{angle} {label}')
    axes[0].set_ylabel('base position [m]')
    axes[1].set_ylabel('base velocity (twist) [m/s]')
    axes[2].set_ylabel('orientation [deg]')
    axes[2].set_xlabel(f.time_label)
    axes[0].set_title('Base states: ' + ', '.join(
        f'{label} ({"solid" if label == "estimate" else "dashed"})' for label in series))
    for axis in axes:
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=7, ncol=2, loc='upper right')
    return f.save(fig, 'states.png')


def _plot_control_effort(f: _Figures) -> Path | None:
    if not f.has(CONTROL_EFFORT):
        f.skip('control effort', f.why_not(CONTROL_EFFORT))
        return None
    data = vector_series(f.bag, CONTROL_EFFORT)
    bounds, source = control_effort_bounds(f.bag)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t = f.seconds(data.stamp_ns)
    for i, axis in enumerate(('x', 'y')):
        axes[i].plot(t, data.values[:, i], color=_COLORS[i], label=f'u_{axis} (QP u_0)')
        if bounds is not None:
            for sign in (1.0, -1.0):
                axes[i].axhline(sign * bounds[i], linestyle='--', color='k', linewidth=1.0,
                                label=f'bound ±{bounds[i]:g}' if sign > 0 else None)
        axes[i].set_ylabel(f'u_{axis} [m/s]')
        axes[i].grid(True, alpha=0.3)
        axes[i].legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel(f.time_label)
    origin = Path(source).name if source.endswith('.yaml') else source
    axes[0].set_title('QP control effort' + (f' (bounds from {origin})' if bounds
                                             else ' (no bounds found)'))
    if bounds is None:
        f.skipped.append(f'control effort: {source}')
        LOG.info('control effort: %s', source)
    return f.save(fig, 'control_effort.png')


def _plot_joint_torques(f: _Figures) -> Path | None:
    if not f.has(JOINT_COMMANDS):
        f.skip('joint torques', f.why_not(JOINT_COMMANDS))
        return None
    from harpy_msgs_py.model import load_model
    limits = load_model().torque_limits
    data = joint_effort_series(f.bag, JOINT_COMMANDS)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    t = f.seconds(data.stamp_ns)
    for axis, leg in zip(axes, ('right', 'left')):
        for k, joint in enumerate(JOINT_NAMES):
            if not joint.startswith(leg):
                continue
            color = _COLORS[k % 3]
            axis.plot(t, data.effort[:, k], color=color, label=joint.removeprefix(f'{leg}_'))
            for sign in (1.0, -1.0):
                axis.axhline(sign * limits[k], linestyle='--', color=color, linewidth=1.0)
        axis.set_ylabel(f'{leg} leg torque [N m]')
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8, loc='upper right', title='dashed: limits', title_fontsize=7)
    axes[-1].set_xlabel(f.time_label)
    axes[0].set_title('Joint torque commands (/joint_commands effort)')
    return f.save(fig, 'joint_torques.png')


def _plot_capture_point(f: _Figures) -> Path | None:
    if not f.has(CAPTURE_POINT):
        f.skip('capture point', f.why_not(CAPTURE_POINT))
        return None
    xi = vector_series(f.bag, CAPTURE_POINT)
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    t = f.seconds(xi.stamp_ns)
    body = [(label, f.odometry(topic)) for label, topic in
            (('body (estimate)', ESTIMATE), ('CoM (estimate)', COM)) if f.has(topic)]
    steps = vector_series(f.bag, FOOTSTEP) if f.has(FOOTSTEP) else None
    for i, (axis, name) in enumerate(zip(axes, ('sagittal x', 'frontal y'))):
        axis.plot(t, xi.values[:, i], color='tab:red', label='capture point ξ')
        for (label, series), style in zip(body, ('-', ':')):
            axis.plot(f.seconds(series.stamp_ns), series.position[:, i], style, color='tab:blue',
                      label=label)
        if steps is not None:
            axis.plot(f.seconds(steps.stamp_ns), steps.values[:, i], color='0.35', linewidth=1.0,
                      drawstyle='steps-post', label='planned foothold')
        axis.set_ylabel(f'{name} [m]')
        axis.grid(True, alpha=0.3)
        axis.legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel(f.time_label)
    axes[0].set_title('Capture point and body position (frame odom)')
    return f.save(fig, 'capture_point.png')


_PLOTS: Sequence[Callable[[_Figures], Path | None]] = (
    _plot_states, _plot_control_effort, _plot_joint_torques, _plot_capture_point)


def plot_bag(path: str | Path, out_dir: str | Path | None = None,
             skipped: list[str] | None = None) -> list[Path]:
    """Write the paper's figures for the bag at ``path`` as PNGs into ``out_dir`` (default
    ``<bag>/plots``): states.png, control_effort.png, joint_torques.png, capture_point.png.

    A figure whose topics are missing is skipped; the reason is appended to ``skipped`` (and
    logged at INFO), as is a control-effort figure drawn without bounds. Returns the paths written.
    """
    import matplotlib
    matplotlib.use('Agg')
    bag = read_bag(path)
    target = Path(out_dir) if out_dir is not None else Path(path) / 'plots'
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BagError(f'cannot create plot folder {target}: {error}') from error
    figures = _Figures(bag, target, skipped if skipped is not None else [])
    written = []
    for plot in _PLOTS:
        result = plot(figures)
        if result is not None:
            written.append(result)
    return written
