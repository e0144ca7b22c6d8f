"""The shared ``main`` of the nodes: init, build, spin, report a bad parameter, shut down."""
from __future__ import annotations

from collections.abc import Callable
import sys
from typing import TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from relloc_ros.ros.params import ParameterError

N = TypeVar('N', bound=Node)


def run_node(name: str, make: Callable[[], N], args: list[str] | None = None,
             done: Callable[[N], bool] | None = None) -> int:
    """Run a node until Ctrl-C/SIGTERM (or until ``done(node)``); return the exit code.

    A ParameterError while building the node prints ``name: message`` on stderr and gives
    exit code 1, with no traceback.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make()
        if done is None:
            rclpy.spin(node)
        else:
            while rclpy.ok() and not done(node):
                rclpy.spin_once(node, timeout_sec=0.1)
    except ParameterError as err:
        print(f'{name}: {err}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
