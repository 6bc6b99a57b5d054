"""Subscriptions on a never-spun node, taken in one batch over real DDS: every delivered message
comes out once, in the order it was received, and the callback never runs."""

from __future__ import annotations

import time

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, String

from harpy_bringup.unspun_inputs import inputs_node, take_delivered
from ros_helpers import poll_until

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)


def test_a_batch_from_two_topics_comes_out_once_in_the_order_sent(ros_context):
    owner = Node('unspun_owner', context=ros_context)
    inputs = inputs_node(owner, 'unspun_owner_inputs', None)
    source = Node('unspun_source', context=ros_context)
    called: list[bytes] = []
    subscriptions = [(name, inputs.create_subscription(msg_type, name, called.append, QOS, raw=True))
                     for name, msg_type in (('/unspun_a', String), ('/unspun_b', Float64))]
    publishers = {'/unspun_a': source.create_publisher(String, '/unspun_a', QOS),
                  '/unspun_b': source.create_publisher(Float64, '/unspun_b', QOS)}
    try:
        poll_until(lambda: all(pub.get_subscription_count() == 1 for pub in publishers.values()),
                   'the subscriptions to match')
        sent = []
        for index in range(10):   # interleaved a, b, b, a, ...: one publisher, one order
            name = '/unspun_a' if index % 3 == 0 else '/unspun_b'
            publishers[name].publish(String(data=str(index)) if name == '/unspun_a' else Float64(data=float(index)))
            sent.append(name)
            time.sleep(0.002)   # reception stamps 2 ms apart, far above their resolution
        taken = []
        deadline = time.monotonic() + 10.0
        while len(taken) < len(sent) and time.monotonic() < deadline:
            time.sleep(0.05)
            taken += take_delivered(subscriptions)
        assert [name for _, name, _ in taken] == sent
        stamps = [received_ns for received_ns, _, _ in taken]
        assert stamps == sorted(stamps) and stamps[0] > 0
        assert take_delivered(subscriptions) == []   # each message is taken once
        assert not called
    finally:
        source.destroy_node()
        inputs.destroy_node()
        owner.destroy_node()
