"""The shared ``main`` of the nodes: init, build, spin, report a bad parameter, shut down.

Executor: rclpy's SingleThreadedExecutor by default, or the one the environment variable
``RELLOC_EXECUTOR`` names (:data:`EXECUTORS`); an unknown name stops the node at start with
exit code 1. Under estimator_node's heaviest input (2 x 1 kHz odometry + 200 Hz sightings,
``relloc bench --only node``, benchmarks/RESULTS.md) rclpy.experimental.EventsExecutor took
about a third less CPU, but its p99 latency was no better (its queue is first in, first out:
after a stall the timer waits behind the queued messages, where the SingleThreadedExecutor
serves timers first), it is experimental in this rclpy and its ``spin()`` is broken (below);
so it is opt-in (``RELLOC_EXECUTOR=events``). The MultiThreadedExecutor (one mutually
exclusive callback group per node, so no parallelism) was the slowest.

The EventsExecutor is never spun with its blocking ``spin()``: in the rclpy 7.1.6 wheel that
call, which waits with no deadline, spun at 100% CPU from the start on a node with timers (the
main thread looping in ``std::chrono::system_clock::now()`` inside the wait while holding the
executor's queue lock, most likely an overflow of the "forever" deadline): no callback ever
ran, and SIGINT and SIGTERM were ignored. ``spin_once`` with a finite timeout waits correctly,
so it is spun that way.

Before rcl reads the command line, a list mixing integers and doubles in a ``-p`` value or a
``--params-file`` (which rcl refuses: a YAML list must have one type) is made a list of doubles
(:func:`widen_arguments`); a command line rcl still cannot read stops the node with its message.
"""
from __future__ import annotations

from collections.abc import Callable
import gc
import os
import sys
import tempfile
from typing import TypeVar

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.duration import Duration
from rclpy.executors import (Executor, ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node
from relloc_ros.dataio.paramsfile import widen_mixed_arrays
from relloc_ros.ros.params import ParameterError
from relloc_ros.ros.transport import apply_fastdds_profile

N = TypeVar('N', bound=Node)

#: Environment variable naming the executor.
EXECUTOR_VARIABLE = 'RELLOC_EXECUTOR'
#: The executors by name: rclpy.experimental.EventsExecutor, rclpy's SingleThreadedExecutor,
#: a MultiThreadedExecutor (its default thread count; the nodes' callbacks share one
#: mutually exclusive group, so they never run in parallel).
EXECUTORS = ('single', 'events', 'multi')
DEFAULT_EXECUTOR = 'single'
#: Longest wait (s) of one spin_once.
SPIN_ONCE_TIMEOUT_S = 0.1
#: Longest wait (s), per publisher, for its reliable subscribers to acknowledge what it sent,
#: when a node ends by itself.
ACK_TIMEOUT_S = 1.0


def executor_name() -> str:
    """Return the executor ``RELLOC_EXECUTOR`` names (the default when unset or empty).

    Raises:
        ParameterError: not one of EXECUTORS.
    """
    name = os.environ.get(EXECUTOR_VARIABLE, '') or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise ParameterError(f'{EXECUTOR_VARIABLE}={name!r} is not one of '
                             f'{", ".join(EXECUTORS)}')
    return name


def make_executor(name: str) -> Executor:
    """Build the executor of that name (one of EXECUTORS) on the default context."""
    if name == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if name == 'multi':
        return MultiThreadedExecutor()
    return SingleThreadedExecutor()


def widen_arguments(args: list[str]) -> tuple[list[str], list[str]]:
    """Return the command line with mixed integer/double lists made doubles, and files written.

    Within each ``--ros-args`` section (up to ``--``): the value of every ``-p``/``--param
    name:=value``, and every ``--params-file`` whose text :func:`widen_mixed_arrays` changes,
    which is replaced by a rewritten copy in the temporary directory (the caller removes the
    files once rcl has read them). A file that cannot be read is left for rcl to report.
    """
    out: list[str] = []
    written: list[str] = []
    in_ros_args = False
    k = 0
    while k < len(args):
        arg = args[k]
        out.append(arg)
        k += 1
        if arg == '--ros-args':
            in_ros_args = True
        elif arg == '--':
            in_ros_args = False
        elif in_ros_args and k < len(args) and arg in ('-p', '--param'):
            name, sep, value = args[k].partition(':=')
            out.append(name + sep + widen_mixed_arrays(value) if sep else args[k])
            k += 1
        elif in_ros_args and k < len(args) and arg == '--params-file':
            path = args[k]
            k += 1
            try:
                with open(path, encoding='utf-8') as f:
                    text = f.read()
            except (OSError, UnicodeDecodeError):
                out.append(path)
                continue
            widened = widen_mixed_arrays(text)
            if widened == text:
                out.append(path)
                continue
            fd, copy = tempfile.mkstemp(prefix='relloc-params-', suffix='.yaml')
            with os.fdopen(fd, 'w', encoding='utf-8') as f:
                f.write(widened)
            written.append(copy)
            out.append(copy)
    return out, written


def run_node(name: str, make: Callable[[], N], args: list[str] | None = None,
             done: Callable[[N], bool] | None = None) -> int:
    """Run a node until Ctrl-C/SIGTERM (or until ``done(node)``); return the exit code.

    A ParameterError while building the node (or a bad RELLOC_EXECUTOR, or a command line rcl
    cannot read) prints ``name: message`` on stderr and gives exit code 1, with no traceback.
    Under Fast DDS the node's endpoints listen on UDP only, so that a node restarted after a
    crash is heard again (relloc_ros.ros.transport).
    """
    apply_fastdds_profile()
    node = None
    executor = None
    code = 0
    argv, written = widen_arguments(list(sys.argv if args is None else args))
    try:
        try:
            rclpy.init(args=argv)
        finally:  # rcl has read the files now
            for path in written:
                os.unlink(path)
        kind = executor_name()
        executor = make_executor(kind)
        node = make()
        executor.add_node(node)
        # Everything built so far (modules, compiled kernels, the node) lives as long as the
        # process: out of the garbage collector's reach, a full collection walks only what
        # the node creates since. Under estimator_node's heaviest load a full collection over
        # the imports (numpy, numba, rclpy: about 150,000 objects) stalled it for 0.2 s, long
        # enough to overflow its input queues.
        gc.collect()
        gc.freeze()
        if done is None and kind != 'events':
            executor.spin()
        else:
            while rclpy.ok() and (done is None or not done(node)):
                executor.spin_once(timeout_sec=SPIN_ONCE_TIMEOUT_S)
            if done is not None and rclpy.ok():
                # Done by itself (sim_node's end, a bag played): what it published last
                # reaches its reliable subscribers before the process ends (sim_node's last
                # /clock was lost otherwise).
                for pub in node.publishers:
                    pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
    except ParameterError as err:
        print(f'{name}: {err}', file=sys.stderr)
        code = 1
    except RCLError as err:
        if rclpy.ok():
            raise
        # rclpy.init refused the command line (a params file or -p value rcl cannot parse)
        print(f'{name}: cannot read the ROS arguments: {err}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
