"""Shared ``main()`` for the stack's nodes: init, build, spin, clean shutdown, clear start-up errors."""

from __future__ import annotations

import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from harpy_msgs_py.model import ModelConfigError
from harpy_msgs_py.params import ParameterConfigError

START_UP_ERRORS = (ModelConfigError, ParameterConfigError)


def run_node(build: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Run the node made by ``build`` until Ctrl-C or shutdown; return the process exit code.

    A bad robot model or parameter file stops start-up with one line naming the problem (exit 2).
    """
    rclpy.init(args=list(args) if args is not None else sys.argv)
    node = None
    try:
        node = build()
        rclpy.spin(node)
    except START_UP_ERRORS as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
