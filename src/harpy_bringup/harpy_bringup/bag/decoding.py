"""Decoding a bag's messages with its own definitions (or rosbags' Jazzy types) into time series."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from mcap.records import Schema
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

from harpy_bringup.bag.reading import Bag, BagMessage, DAMAGED_ERRORS, DEFINITION_SEPARATOR
from harpy_bringup.bag_writer import BagError
from harpy_msgs_py.names import JOINT_NAMES
from harpy_msgs_py.spatial import yaw_angles

LOG = logging.getLogger(__name__)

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
    parts = text.split(DEFINITION_SEPARATOR)[1:] if text.startswith(f'{DEFINITION_SEPARATOR}IDL: ') else [text]
    for part in parts:
        types.update(get_types_from_idl(part.split('\n', 1)[1] if part.startswith('IDL: ') else part))
    return types


def typestore_for(bag: Bag, topic: str) -> Any | None:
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
    store = typestore_for(bag, topic)
    type_name = bag.type_of(topic)
    if store is None:
        raise BagError(f'{bag.info.path}: topic {topic}: type {type_name or "unknown"} cannot be decoded '
                       '(no definition in the bag, and not a ROS 2 Jazzy type)')

    def decode_record(record: BagMessage) -> Any:
        try:
            return store.deserialize_cdr(record.data, type_name)
        except (SerdeError, *DAMAGED_ERRORS, IndexError, KeyError) as error:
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


def stamp_ns(record: BagMessage, message: Any) -> int:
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
    return np.column_stack([roll, pitch, yaw_angles(q)])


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
    stamps = np.array([stamp_ns(r, m) for r, m in rows], dtype=np.int64)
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
    stamps = np.array([stamp_ns(r, m) for r, m in rows], dtype=np.int64)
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
    stamps = np.array([stamp_ns(r, m) for r, m in rows], dtype=np.int64)
    return JointSeries(stamps, effort)
