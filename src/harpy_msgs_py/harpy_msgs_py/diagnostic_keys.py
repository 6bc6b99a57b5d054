"""The one naming scheme of /diagnostics key-values (pure Python; see :mod:`harpy_msgs_py.contract`).

Counters of one family are ``<family> <key>`` (a space between, e.g. ``pending joints``,
``sync odom.missing``, ``status solved``). Rejected input messages are the family ``rejected`` keyed
``<source>/<reason>``: the topic the message came on (or a node-internal stage such as ``plan``)
and the reason code the converters raise, e.g. ``rejected /joint_states/not_finite``; every node
that rejects input also reports ``rejected_total``. The planner reports the QP box bounds it plans
with as ``u_max_x``/``u_max_y`` (m/s), which the bag plots read.
"""

from __future__ import annotations

from typing import Any, Mapping

REJECTED = 'rejected'
REJECTED_TOTAL = 'rejected_total'
U_MAX_X = 'u_max_x'
U_MAX_Y = 'u_max_y'
"""The planner's QP box bounds |u_x|, |u_y| in use, m/s."""


def rejection_key(source: str, reason: str) -> str:
    """Key of one kind of rejection inside the ``rejected`` family: ``<source>/<reason>``."""
    return f'{source}/{reason}'


def counter_values(family: str, counts: Mapping[str, int]) -> dict[str, int]:
    """Diagnostic key-values ``<family> <key>`` of ``counts``, sorted by key."""
    return {f'{family} {key}': count for key, count in sorted(counts.items())}


def rejection_values(counts: Mapping[str, int]) -> dict[str, int]:
    """``rejected_total`` and the ``rejected <source>/<reason>`` counters of ``counts``."""
    return {REJECTED_TOTAL: sum(counts.values()), **counter_values(REJECTED, counts)}


def counters(values: Mapping[str, Any], family: str) -> dict[str, int]:
    """The counters of ``family`` in diagnostic key-values (string values as published), by key."""
    prefix = f'{family} '
    return {key[len(prefix):]: int(value) for key, value in values.items() if key.startswith(prefix)}
