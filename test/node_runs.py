"""Run a node process until it logs a line, keep it up a moment, then interrupt it.

Shared by the tests that start nodes outside the DDS fixtures (params files, colcon install).
"""
import signal
import subprocess
import threading
import time


def run_until_line_then_interrupt(command, env, expected, up_s=2.0, timeout_s=20.0, cwd=None):
    """Start a node, wait for a log line, let it run up_s more, SIGINT it; return (rc, output).

    The process is stopped with SIGINT (SIGTERM if it ignores that), never SIGKILL.
    """
    proc = subprocess.Popen(command, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    seen = threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line)
            if expected in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + timeout_s
        while not seen.is_set() and proc.poll() is None and time.monotonic() < deadline:
            seen.wait(0.05)
        still_up = False
        if seen.is_set():
            time.sleep(up_s)
            still_up = proc.poll() is None
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if proc.poll() is None:
                proc.send_signal(sig)
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    pass
        rc = proc.wait(timeout=10)
        reader.join(timeout=5)
    output = ''.join(lines)
    assert seen.is_set(), f'no {expected!r} within {timeout_s:g} s (exit {rc}):\n{output}'
    assert still_up, f'exited within {up_s:g} s of starting (exit {rc}):\n{output}'
    return rc, output
