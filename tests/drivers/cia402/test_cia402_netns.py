"""Two processes over python-can ``udp_multicast`` inside a private network namespace.

The test re-runs this file as a script under ``unshare -n`` (loopback only, multicast
routed to ``lo``); the script starts ``python -m hobsync.simulators.cia402`` as a second
process and drives two of its nodes with the real driver.  Skipped, with the reason, where
``unshare -n`` is not available (not root, no user namespaces, no ``ip``).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

GROUP = "239.74.163.2"
SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
PROFILE = os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "profiles", "drives", "hobsync-cia402.toml"
)


def _netns_reason() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip not installed"
    probe = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True, text=True, timeout=20)
    if probe.returncode != 0:
        return f"unshare -n not permitted here: {probe.stderr.strip() or probe.returncode}"
    return None


@pytest.mark.netns
def test_driver_and_simulator_in_two_processes_over_udp_multicast() -> None:
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    cmd = [
        "unshare",
        "-n",
        "sh",
        "-c",
        f"{SETUP} && exec {sys.executable} {os.path.abspath(__file__)} --body",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"body failed:\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert abs(result["velocity_3"] - 200_000) < 0.03 * 200_000
    assert abs(result["position_error_4"]) < 5_000
    assert result["echoes_dropped"] > 0  # udp_multicast echoed our own frames; they were filtered
    assert result["simulator_rc"] == 0


def _body() -> None:
    """Runs inside the namespace: simulator process + master in this process."""
    from hobsync.drivers.base import DriveSpec, Mode, Setpoint
    from hobsync.drivers.cia402 import Cia402Plugin

    spec = f"udp_multicast:{GROUP}"
    sim = subprocess.Popen(
        [sys.executable, "-m", "hobsync.simulators.cia402", "--bus", spec, "--node", "3", "--node", "4"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert sim.stdout is not None
        line = sim.stdout.readline()  # bounded by the outer timeout
        assert line.startswith("READY 3,4"), line
        bus = Cia402Plugin.create_bus(spec, {})
        bus.open()
        loose = {"drive_consumer_ms": 3000, "master_consumer_ms": 3000}
        b = Cia402Plugin.create_drive(DriveSpec("B", 3, PROFILE, 0.004, loose), bus)
        c = Cia402Plugin.create_drive(DriveSpec("C", 4, PROFILE, 0.004, loose), bus)
        b.configure()
        c.configure()
        owner = object()
        for d, mode in ((b, Mode.CSV), (c, Mode.CSP)):
            d.claim(owner)
            d.activate(mode)
        start: int | None = None
        for k in range(1, 400):
            bus.begin_cycle(k, 0.2)
            ab, ac = b.read(), c.read()
            if b.is_enabled:
                b.write(Setpoint(velocity_counts_per_s=200_000), owner=owner)
            if c.is_enabled:
                start = ac.position_counts if start is None else start
                c.write(Setpoint(position_counts=start + 50_000), owner=owner)
            bus.end_cycle(k)
        result = {
            "velocity_3": ab.velocity_counts_per_s,
            "position_error_4": (start or 0) + 50_000 - ac.position_counts,
            "echoes_dropped": bus.listener.echoes_dropped,
        }
        b.shutdown()
        c.shutdown()
        bus.close()
    finally:
        sim.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        while sim.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if sim.poll() is None:
            sim.kill()
    result["simulator_rc"] = sim.wait()
    print(json.dumps(result))


if __name__ == "__main__" and "--body" in sys.argv:
    _body()
