"""Robots on separate hosts, on one machine: network namespaces joined by a bridge.

:class:`Network` makes one namespace per host (``<tag>_<host>``, loopback up, one veth
interface ``eth0`` with address 10.213.0.<k>/24 and a multicast route through it) and a
namespace ``<tag>_br`` holding the bridge that every host's veth peer (``v<k>``) is a port of.
Nothing is made in the machine's own namespace and nothing routes out of the bridge's: DDS
traffic stays between the namespaces.

Processes in a host namespace (:meth:`Network.start`) run with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (discovery by multicast across the bridge) and UDP as
Fast DDS's only transport: with its default shared-memory transport, processes on one machine
would talk through /dev/shm whatever the network between them, and a link taken down would cut
nothing. The ``ip`` command that starts them keeps the caller's environment
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``); only the process inside sees ``SUBNET``.

:meth:`Network.cut` and :meth:`Network.heal` take a host's link down and up (its port on the
bridge). :meth:`Network.close` stops the processes (SIGINT first) and deletes the namespaces,
their links going with them; the context manager calls it also when the test fails.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys
from types import TracebackType

from ros_processes import RosProcess

#: The subnet of the hosts (private, only inside the namespaces).
SUBNET = '10.213.0'


def _ip(*args: str) -> None:
    """Run one ``ip`` command; raise RuntimeError with its message when it fails."""
    done = subprocess.run(['ip', *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def why_not() -> str | None:
    """Return why namespaces cannot be made here (None if they can): a test skips with it."""
    if sys.platform != 'linux':
        return 'network namespaces are Linux only'
    if shutil.which('ip') is None:
        return "no 'ip' command (iproute2)"
    if os.geteuid() != 0:
        return 'making network namespaces needs root'
    probe = f'rlprobe{os.getpid()}'
    try:
        _ip('netns', 'add', probe)
    except RuntimeError as err:
        return f'cannot make a network namespace: {err}'
    try:
        _ip('-n', probe, 'link', 'add', 'b0', 'type', 'bridge')
    except RuntimeError as err:
        return f'cannot make a bridge in a namespace: {err}'
    finally:
        subprocess.run(['ip', 'netns', 'del', probe], capture_output=True, check=False)
    return None


class Network:
    """Host namespaces on a bridge (module docstring); a context manager.

    Args:
        tag: prefix of the namespaces' names (unique to the test run).
        hosts: the hosts' names, in order (addresses .1, .2, ...).
        domain_id: ROS_DOMAIN_ID of every process started in them.
        log_dir: where the processes' output goes.
    """

    def __init__(self, tag: str, hosts: tuple[str, ...], domain_id: int, log_dir: Path) -> None:
        """Record the layout; ``make`` makes it."""
        self.tag, self.hosts, self.domain_id, self.log_dir = tag, hosts, domain_id, log_dir
        self.made: list[str] = []
        self.processes: list[RosProcess] = []

    def namespace(self, host: str) -> str:
        """Return the namespace of a host."""
        return f'{self.tag}_{host}'

    def _port(self, host: str) -> str:
        return f'v{self.hosts.index(host) + 1}'

    def make(self) -> Network:
        """Make the bridge's namespace and each host's, linked; return self."""
        bridge = f'{self.tag}_br'
        _ip('netns', 'add', bridge)
        self.made.append(bridge)
        _ip('-n', bridge, 'link', 'add', 'br0', 'type', 'bridge')
        _ip('-n', bridge, 'link', 'set', 'br0', 'up')
        for k, host in enumerate(self.hosts, start=1):
            ns = self.namespace(host)
            _ip('netns', 'add', ns)
            self.made.append(ns)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', bridge, 'link', 'add', f'v{k}', 'type', 'veth', 'peer', 'name', 'eth0',
                'netns', ns)
            _ip('-n', bridge, 'link', 'set', f'v{k}', 'master', 'br0')
            _ip('-n', bridge, 'link', 'set', f'v{k}', 'up')
            _ip('-n', ns, 'addr', 'add', f'{SUBNET}.{k}/24', 'dev', 'eth0')
            _ip('-n', ns, 'link', 'set', 'eth0', 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', 'eth0')
        return self

    def start(self, host: str, executable: str, *ros_args: str, name: str,
              command: list[str] | None = None) -> RosProcess:
        """Start a node (or ``command``) in a host's namespace (module docstring)."""
        inner = command or [sys.executable, '-m', f'relloc_ros.ros.{executable}', '--ros-args',
                            *ros_args]
        wrapped = ['ip', 'netns', 'exec', self.namespace(host), 'env',
                   'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET', 'FASTDDS_BUILTIN_TRANSPORTS=UDPv4',
                   *inner]
        proc = RosProcess(executable, self.domain_id, self.log_dir, name=name, command=wrapped)
        self.processes.append(proc)
        return proc

    def cut(self, host: str) -> None:
        """Take a host's link down (its port on the bridge)."""
        _ip('-n', f'{self.tag}_br', 'link', 'set', self._port(host), 'down')

    def heal(self, host: str) -> None:
        """Bring a host's link up again."""
        _ip('-n', f'{self.tag}_br', 'link', 'set', self._port(host), 'up')

    def close(self) -> list[str]:
        """Stop every process, delete every namespace made; return what could not be deleted."""
        for proc in self.processes:
            proc.stop()
        left = []
        for ns in reversed(self.made):
            done = subprocess.run(['ip', 'netns', 'del', ns], capture_output=True, text=True,
                                  check=False)
            if done.returncode != 0:
                left.append(f'{ns}: {done.stderr.strip()}')
        self.made = []
        return left

    def __enter__(self) -> Network:
        """Make the network (closed again if making it fails half way)."""
        try:
            return self.make()
        except BaseException:
            self.close()
            raise

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 tb: TracebackType | None) -> None:
        """Stop the processes and delete the namespaces."""
        left = self.close()
        assert not left, f'namespaces left behind: {left}'


def namespaces_with(tag: str) -> list[str]:
    """Return the network namespaces whose names start with ``tag`` (to check the clean-up)."""
    done = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True, check=False)
    return [line.split()[0] for line in done.stdout.splitlines()
            if line.strip() and line.split()[0].startswith(tag)]


__all__ = ['Network', 'namespaces_with', 'why_not']
