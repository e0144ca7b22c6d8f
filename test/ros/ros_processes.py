"""Test processes over DDS: one node or ``relloc`` command per process, output in files.

Shared by test/ros/conftest.py and the tests that start ``relloc`` tools; its own module (not
conftest) so that test files can import it.

Fast DDS shared-memory files (for the crash test, which kills a node on purpose): each
participant makes a segment ``/dev/shm/fastrtps_<16 hex>`` and ports ``fastrtps_port<N>`` (with
``sem.fastrtps_port<N>_mutex``), each with a lock file ``<name>_el`` (or ``_sl``) that its
owner holds an flock on while it lives. Which files are a process's is therefore read from
/proc/locks (the pid holding each lock file's inode); once that process is dead, a lock file
nobody holds marks a zombie, as ``fastdds shm clean`` decides it.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import re
import signal
import subprocess
import sys

from relloc_ros.bench.nodeload import NODE_PACKAGES

#: The repository.
ROOT = Path(__file__).resolve().parents[2]
#: Seconds a process gets to exit after SIGINT, then after SIGTERM.
STOP_TIMEOUT_S = 5.0
#: Where Fast DDS keeps its shared-memory files on Linux.
SHM_DIR = Path('/dev/shm')
#: Lock files of Fast DDS segments and ports.
_SHM_LOCK = re.compile(r'^fastrtps_(port\d{1,5}|[0-9a-z]{16})_(el|sl)$')


def ros_env(domain_id: int) -> dict[str, str]:
    """Environment of a node process: its domain, localhost discovery, unbuffered output.

    PYTHONFAULTHANDLER: a process that dies of a fatal signal (SIGSEGV, SIGABRT) writes every
    thread's Python stack to its stderr first, which the failed test's report shows.
    """
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0', PYTHONFAULTHANDLER='1')
    env.pop('ROS_STATIC_PEERS', None)
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


class RosProcess:
    """One node process (``python -m relloc_ros.<package>.<executable>``), output in files.

    Args:
        executable: module name in relloc_ros.ros (or a load tool of relloc_ros.bench,
            nodeload.NODE_PACKAGES), e.g. 'estimator_node'.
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
        package = NODE_PACKAGES.get(executable, 'ros')
        self.command = command or [sys.executable, '-m', f'relloc_ros.{package}.{executable}',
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

    @property
    def pid(self) -> int:
        """Process id."""
        return self.popen.pid

    def crash(self) -> int:
        """Kill it with SIGKILL, as a crash would, and reap it; return its exit code.

        Only for tests that simulate a crash: the process leaves its Fast DDS files in
        /dev/shm (see :func:`fastdds_lock_files` and :func:`remove_zombie_fastdds_files`).
        """
        self.popen.send_signal(signal.SIGKILL)
        return self.popen.wait(timeout=STOP_TIMEOUT_S)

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


class RellocProcess(RosProcess):
    """One ``python -m relloc_ros.cli ARGS`` process on a domain, output in files."""

    def __init__(self, args: list[str], domain_id: int, log_dir: Path, name: str) -> None:
        """Start the process (in the repository, as a user would)."""
        super().__init__(name, domain_id, log_dir, name=name,
                         command=[sys.executable, '-m', 'relloc_ros.cli', *args], cwd=ROOT)


def _flock_holders() -> dict[tuple[int, int, int], set[int]]:
    """(major, minor, inode) -> pids holding an flock on that file, from /proc/locks."""
    holders: dict[tuple[int, int, int], set[int]] = {}
    for line in Path('/proc/locks').read_text().splitlines():
        fields = line.split()
        if '->' in fields:  # a waiter, not a holder
            continue
        # "1: FLOCK  ADVISORY  WRITE 1234 00:1c:5678 0 EOF" (device numbers in hex)
        if len(fields) >= 6 and fields[1] == 'FLOCK':
            major, minor, inode = fields[5].split(':')
            key = (int(major, 16), int(minor, 16), int(inode))
            holders.setdefault(key, set()).add(int(fields[4]))
    return holders


def _file_key(stat: os.stat_result) -> tuple[int, int, int]:
    return os.major(stat.st_dev), os.minor(stat.st_dev), stat.st_ino


def fastdds_lock_files(pid: int) -> set[Path]:
    """Return the Fast DDS lock files in SHM_DIR on which process pid holds an flock."""
    holders = _flock_holders()
    return {Path(entry.path) for entry in os.scandir(SHM_DIR)
            if _SHM_LOCK.match(entry.name)
            and pid in holders.get(_file_key(entry.stat()), set())}


def fastdds_lock_holders(lock_file: Path) -> set[int]:
    """Return the pids holding an flock on a lock file (none when it is free or gone)."""
    try:
        key = _file_key(lock_file.stat())
    except FileNotFoundError:
        return set()
    return _flock_holders().get(key, set())


def fastdds_files_of(lock_file: Path) -> list[Path]:
    """Return the files a Fast DDS lock file stands for: its segment or port, the lock, a mutex."""
    base = lock_file.with_name(lock_file.name[:-3])
    files = [base, lock_file]
    if base.name.startswith('fastrtps_port'):
        files.append(base.with_name(f'sem.{base.name}_mutex'))
    return files


def remove_zombie_fastdds_files(lock_files: set[Path]) -> list[Path]:
    """Remove the files of each lock file that no live process holds; return those removed.

    The lock is taken (non-blocking) and held while the files go, so a lock file still held, or
    taken again by a new participant that reuses a port, keeps its files.
    """
    removed: list[Path] = []
    for lock_file in sorted(lock_files):
        try:
            handle = open(lock_file, 'rb')
        except FileNotFoundError:
            continue
        with handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # alive: held by its owner (or reused by a new one)
            for path in fastdds_files_of(lock_file):
                try:
                    path.unlink()
                    removed.append(path)
                except FileNotFoundError:
                    pass
    return removed


def _shm_files_in_use(directory: Path = SHM_DIR) -> set[str]:
    """Return the names of the files in directory some process has open or mapped (/proc)."""
    used: set[str] = set()
    prefix = f'{directory}/'
    for pid in (p for p in os.listdir('/proc') if p.isdigit()):
        try:
            for fd in os.scandir(f'/proc/{pid}/fd'):
                target = os.readlink(fd.path)
                if target.startswith(prefix):
                    used.add(target[len(prefix):].split(' ')[0])
            with open(f'/proc/{pid}/maps') as maps:
                for line in maps:
                    at = line.find(prefix)
                    if at >= 0:
                        used.add(line[at + len(prefix):].split(' ')[0].strip())
        except (FileNotFoundError, PermissionError, ProcessLookupError, NotADirectoryError):
            continue
    return used


#: Fast DDS's files in SHM_DIR: segments and ports, their lock files, the ports' mutexes.
_FASTDDS_FILE = re.compile(r'^(sem\.)?(fastrtps_(port\d{1,5}|[0-9a-z]{16}))(_el|_sl|_mutex)?$')


def remove_unused_fastdds_files(directory: Path = SHM_DIR) -> list[str]:
    """Remove every Fast DDS file in directory that no live process has open or mapped.

    Left by processes that died without cleaning up (a crash, a SIGKILL), with or without their
    lock files; a participant that later opens the same port name finds the dead one's state in
    it. The suite removes them at its start (test/conftest.py), before any process of its own:
    a file a running participant uses is open or mapped by it, and is kept, and so are the
    lock file and the mutex of a segment or port in use (a mutex is not held open). Returns the
    names removed.
    """
    used = _shm_files_in_use(directory)
    removed = []
    for entry in os.scandir(directory):
        match = _FASTDDS_FILE.match(entry.name)
        if not match or entry.name in used or match.group(2) in used:
            continue
        try:
            os.unlink(entry.path)
            removed.append(entry.name)
        except (FileNotFoundError, PermissionError):
            continue
    return sorted(removed)
