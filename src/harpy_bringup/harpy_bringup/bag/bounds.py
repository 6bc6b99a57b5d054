"""The control-effort QP bounds a recorded run used, for the control-effort plot."""

from __future__ import annotations

import math

from harpy_bringup.bag.decoding import decode_messages
from harpy_bringup.bag.reading import Bag
from harpy_bringup.bag.topics import DIAGNOSTICS, PLOTTED_TYPES
from harpy_msgs_py.diagnostic_keys import U_MAX_X, U_MAX_Y


def _positive(text: str) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) and value > 0.0 else None


def control_effort_bounds(bag: Bag) -> tuple[tuple[float, float] | None, str]:
    """The QP's box bounds (|u_x| <= bx, |u_y| <= by, m/s) and where they came from.

    The planner publishes the bounds it plans with on /diagnostics (keys ``u_max_x``/``u_max_y``,
    :mod:`harpy_msgs_py.diagnostic_keys`); the bag's latest such report is used, so a run-time
    change counts. ``(None, reason)`` when the bag has none.
    """
    if bag.type_of(DIAGNOSTICS) == PLOTTED_TYPES[DIAGNOSTICS] and bag.can_decode(DIAGNOSTICS):
        for _, message in reversed(decode_messages(bag, DIAGNOSTICS)):
            for status in message.status:
                values = {kv.key: kv.value for kv in status.values}
                x, y = _positive(values.get(U_MAX_X)), _positive(values.get(U_MAX_Y))
                if x is not None and y is not None:
                    return (x, y), f'{DIAGNOSTICS} ({status.name})'
    return None, f'no QP bound ({U_MAX_X}, {U_MAX_Y}) on {DIAGNOSTICS} in the bag; bounds not drawn'
