"""Reading rosbag2 bags (MCAP or sqlite3) into memory, and recovering damaged MCAP files (no rclpy).

See :mod:`harpy_bringup.bag_tools` for what is read and how a killed recorder's file is handled."""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader, ReaderError

from harpy_bringup.bag_writer import METADATA_FILE, BagError


LOG = logging.getLogger(__name__)

STORAGES = ('mcap', 'sqlite3')
"""rosbag2 storage plugins whose bags harpy reads."""

DAMAGED_ERRORS = (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError, RuntimeError,
            zstandard.ZstdError, MemoryError)
"""What parsing the cut-off or corrupted tail of an MCAP file can raise (RuntimeError: lz4)."""

_ROSBAGS_FAILED = (ReaderError, OSError, KeyError, ValueError, AssertionError, struct.error,
                   zstandard.ZstdError, RuntimeError)
"""What rosbags raises on a bag it cannot read (AssertionError: some malformed MCAP records)."""

DEFINITION_SEPARATOR = '=' * 80 + '\n'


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
        from harpy_bringup.bag.decoding import typestore_for
        return typestore_for(self, topic) is not None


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
        except DAMAGED_ERRORS as error:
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
        except DAMAGED_ERRORS as error:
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
