"""The child processes of a ``companion sitl`` run, the loopback ports they are given, and the run's one error.

Every run (beside sim-bridge, :mod:`companion.sitl.bundled`, or beside a real SITL binary,
:mod:`companion.sitl.real`) starts the daemon and a world as :class:`Process` children, each the
leader of its own session, whose output lines a thread collects; a run that cannot go on raises
:class:`SitlError`, which the command line prints as one line.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path


class SitlError(RuntimeError):
    pass


class Process:
    """A child process whose output lines are collected by a thread; ``cwd``: a working directory of its own."""

    def __init__(self, name: str, argv: list[str], env=None, cwd: Path | None = None):
        self.name = name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     env=env, cwd=cwd, start_new_session=True)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        seen = 0
        while time.monotonic() < deadline:
            while seen < len(self.lines):
                if pattern in self.lines[seen]:
                    return self.lines[seen]
                seen += 1
            if self.proc.poll() is not None and seen >= len(self.lines):
                break
            time.sleep(0.01)
        raise SitlError(f"{self.name}: no {pattern!r} within {timeout_s:g} s; output: {' | '.join(self.lines[-5:])}")

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        self._thread.join(1.0)
        return self.proc.returncode


def python_module(module: str) -> list[str]:
    """The argv that runs ``module`` with this interpreter."""
    return [sys.executable, "-m", module]


def interrupt(*_):
    """A SIGTERM handler: the run stops as on Ctrl-C (its ``finally`` stops the children)."""
    raise KeyboardInterrupt


def udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def free_instances(ports, count: int):
    """The instance numbers below ``count`` whose UDP ports (``ports(instance)``, which the SITL binds on every
    interface) are all free now, so that two runs (or another SITL) on one machine do not share a port."""
    return (i for i in range(count) if all(udp_port_free(p) for p in ports(i)))


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
