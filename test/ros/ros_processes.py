"""Test processes over DDS: one node or ``relloc`` command per process, output in files.

Shared by test/ros/conftest.py and the tests that start ``relloc`` tools; its own module (not
conftest) so that test files can import it.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys

#: Seconds a process gets to exit after SIGINT, then after SIGTERM.
STOP_TIMEOUT_S = 5.0


def ros_env(domain_id: int) -> dict[str, str]:
    """Environment of a node process: its domain, localhost discovery, unbuffered output."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    env.pop('ROS_STATIC_PEERS', None)
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


class RosProcess:
    """One node process (``python -m relloc_ros.ros.<executable>``), output in files.

    Args:
        executable: module name in relloc_ros.ros, e.g. 'estimator_node'.
        domain_id: its ROS_DOMAIN_ID.
        log_dir: where its stdout and stderr go.
        ros_args: what follows ``--ros-args`` (remaps ``-r``, parameters ``-p``).
        name: label of the log files (defaults to the executable).
    """

    def __init__(self, executable: str, domain_id: int, log_dir: Path,
                 ros_args: list[str] | None = None, name: str | None = None,
                 command: list[str] | None = None, cwd: Path | None = None) -> None:
        """Start the process (``command`` replaces the node command, e.g. for ``relloc``)."""
        self.name = name or executable
        self.stdout_path = log_dir / f'{self.name}.stdout.log'
        self.stderr_path = log_dir / f'{self.name}.stderr.log'
        self.command = command or [sys.executable, '-m', f'relloc_ros.ros.{executable}',
                                   '--ros-args', *(ros_args or [])]
        with open(self.stdout_path, 'wb') as out, open(self.stderr_path, 'wb') as err:
            self.popen = subprocess.Popen(self.command, env=ros_env(domain_id), cwd=cwd,
                                          stdin=subprocess.DEVNULL, stdout=out, stderr=err)

    @property
    def returncode(self) -> int | None:
        """Exit code, None while it runs."""
        return self.popen.poll()

    def output(self) -> str:
        """Return everything it wrote so far, stdout then stderr."""
        return (self.stdout_path.read_text(errors='replace')
                + self.stderr_path.read_text(errors='replace'))

    def wait(self, timeout: float) -> int:
        """Wait for it to exit by itself; return its code (TimeoutExpired after timeout)."""
        return self.popen.wait(timeout=timeout)

    def stop(self) -> int:
        """Stop it with SIGINT, SIGTERM if it ignores that, SIGKILL as the last resort."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                continue
        return self.popen.wait()

    def report(self) -> str:
        """Describe it for a failure message: command, exit code, output."""
        return (f'$ {" ".join(self.command)}\n(exit code {self.returncode})\n'
                f'{self.output()}')
