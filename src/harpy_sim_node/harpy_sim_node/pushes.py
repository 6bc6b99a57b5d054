"""Scripted pushes on the torso (test disturbances): the :class:`Push` type and its text form
'T:FX,FY[,FZ][:DUR]'. Plain Python, no PyBullet and no ROS, so the CLI, the studies and the tests
can build and parse pushes without loading the simulation; :class:`harpy_sim_node.world.HarpyWorld`
applies them."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Push:
    """Scripted push on the torso centre: ``force_world`` N (world frame) from ``start_s`` for
    ``duration_s`` seconds of sim time."""

    start_s: float
    force_world: tuple[float, float, float]
    duration_s: float

    DEFAULT_DURATION_S = 0.1

    def as_text(self) -> str:
        """'T:FX,FY[,FZ]:DUR', the form :func:`parse_pushes` reads."""
        fx, fy, fz = self.force_world
        force = f'{fx:g},{fy:g}' + (f',{fz:g}' if fz else '')
        return f'{self.start_s:g}:{force}:{self.duration_s:g}'


def parse_push(text: str) -> Push:
    """Parse 'T:FX,FY[,FZ][:DUR]' (s, N, s; DUR defaults to 0.1 s) into a :class:`Push`.

    Raises ValueError naming what is wrong (this is user input: CLI and sim node parameter).
    """
    parts = text.strip().split(':')
    if len(parts) not in (2, 3):
        raise ValueError(f'push must be T:FX,FY[:DUR], got {text!r}')
    try:
        start = float(parts[0])
        force = [float(value) for value in parts[1].split(',')]
        duration = float(parts[2]) if len(parts) == 3 else Push.DEFAULT_DURATION_S
    except ValueError:
        raise ValueError(f'push {text!r}: T, FX, FY and DUR must be numbers') from None
    if len(force) not in (2, 3):
        raise ValueError(f'push {text!r}: the force must be FX,FY or FX,FY,FZ')
    if not all(math.isfinite(value) for value in [start, duration, *force]):
        raise ValueError(f'push {text!r}: values must be finite')
    if start < 0.0 or duration <= 0.0:
        raise ValueError(f'push {text!r}: needs T >= 0 and DUR > 0')
    return Push(start, (force[0], force[1], force[2] if len(force) == 3 else 0.0), duration)


def parse_pushes(text: str) -> tuple[Push, ...]:
    """Parse a ';'-separated list of pushes ('' = none)."""
    return tuple(parse_push(item) for item in text.split(';') if item.strip())
