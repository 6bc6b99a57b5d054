"""Subscriptions that no executor serves, taken in batches in the order they were received.

A node that needs every message of a fast topic but no wake-up per message (the recorder, the marker
node) puts its subscriptions on a second node that is never spun, and a timer of its own takes what
was delivered: the take rclpy's executors do (``Subscription.handle.take_message``), without their
per-message dispatch. The middleware's reception timestamps order a batch.
"""

from __future__ import annotations

from typing import Iterable, Sequence

from rclpy.node import Node
from rclpy.subscription import Subscription


def inputs_node(owner: Node, name: str, cli_args: Sequence[str] | None) -> Node:
    """A node, never to be spun, for the input subscriptions of ``owner``: in its context and with
    its arguments ``cli_args`` (so topic remaps apply to both), without parameter services."""
    return Node(name, context=owner.context, cli_args=cli_args, start_parameter_services=False)


def served_by_no_executor(_data: bytes) -> None:
    """Callback of an input subscription: its node is never spun, so it never runs."""


def take_delivered(subscriptions: Iterable[tuple[str, Subscription]]) -> list[tuple[int, str, bytes]]:
    """Take every message delivered to ``subscriptions`` ((topic name, raw subscription) pairs);
    return them as (reception time ns, topic name, CDR bytes) in the order received (a message
    without a reception timestamp counts as received at 0; ties keep the order taken)."""
    arrived: list[tuple[int, int, str, bytes]] = []
    for name, subscription in subscriptions:
        with subscription.handle:
            while (taken := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                data, info = taken
                arrived.append((info.get('received_timestamp') or 0, len(arrived), name, data))
    arrived.sort()
    return [(received_ns, name, data) for received_ns, _, name, data in arrived]
