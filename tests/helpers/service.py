"""Start ``hobsync serve`` as its own process on a loopback port and talk to it with httpx.

:func:`start_service` launches ``python -m hobsync.controller serve ... --listen
127.0.0.1:0``, reads the port the service announces on its first line, and returns a
:class:`Service` (its base URL, an ``httpx.Client``, the process).  :meth:`Service.stop`
sends SIGINT (the service stops a moving machine, closes and exits 0) and returns the exit
code.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
LISTENING = re.compile(r"listening on (http://127\.0\.0\.1:\d+)")
TIMEOUT_START_S = 60.0


@dataclass
class Service:
    url: str
    proc: subprocess.Popen[str]
    client: httpx.Client
    output: list[str]  #: the lines the process printed (drained in a thread)

    def get(self, path: str, **kw: Any) -> httpx.Response:
        return self.client.get(self.url + path, **kw)

    def post(self, path: str, body: Any = None, **kw: Any) -> httpx.Response:
        return self.client.post(self.url + path, json=body, **kw)

    def put(self, path: str, body: Any = None, **kw: Any) -> httpx.Response:
        return self.client.put(self.url + path, json=body, **kw)

    def status(self) -> dict[str, Any]:
        r = self.get("/api/status")
        assert r.status_code == 200, r.text
        return r.json()

    def wait(
        self, cond: Callable[[dict[str, Any]], bool], timeout_s: float = 120.0, poll_s: float = 0.05
    ) -> dict[str, Any]:
        """Poll the status until ``cond(status)`` (wall-clock timeout: the service is paced)."""
        t_end = time.monotonic() + timeout_s
        while True:
            st = self.status()
            if cond(st):
                return st
            if time.monotonic() > t_end:
                raise AssertionError(f"timed out waiting; last status: {st}")
            time.sleep(poll_s)

    def stop(self) -> int:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def start_service(*args: str, cwd: Path = ROOT, token: str | None = None) -> Service:
    """``hobsync serve ARGS --listen 127.0.0.1:0`` as a process; waits for its port."""
    cmd = [sys.executable, "-m", "hobsync.controller", "serve", "--listen", "127.0.0.1:0", *args]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    assert proc.stdout is not None
    t_end = time.monotonic() + TIMEOUT_START_S
    lines = []
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = LISTENING.search(line)
        if m:
            headers = {"Authorization": f"Bearer {token}"} if token else {}
            svc = Service(m.group(1), proc, httpx.Client(timeout=30.0, headers=headers), lines)
            threading.Thread(target=_drain, args=(proc, lines), daemon=True).start()
            return svc
    proc.kill()
    raise AssertionError("the service did not start:\n" + "".join(lines))


def _drain(proc: subprocess.Popen[str], lines: list[str]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line)
