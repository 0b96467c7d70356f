"""Two processes over python-can ``udp_multicast`` inside a private network namespace.

The test re-runs this file as a script under ``unshare -n`` (loopback only, multicast
routed to ``lo``); the script starts ``python -m hobsync.simulators.cia402`` as a second
process and drives two of its nodes with the real driver.  Skipped, with the reason, where
``unshare -n`` is not available (not root, no user namespaces, no ``ip``).
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Any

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


def _in_netns(flag: str) -> dict[str, Any]:
    """Run this file with ``flag`` inside ``unshare -n`` (skipped, with the reason, where
    that is not possible); returns the JSON its last line prints."""
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    cmd = [
        "unshare",
        "-n",
        "sh",
        "-c",
        f"{SETUP} && exec {sys.executable} {os.path.abspath(__file__)} {flag}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"body failed:\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.netns
def test_driver_and_simulator_in_two_processes_over_udp_multicast() -> None:
    result = _in_netns("--body")
    assert abs(result["velocity_3"] - 200_000) < 0.03 * 200_000
    assert abs(result["position_error_4"]) < 5_000
    assert result["echoes_dropped"] > 0  # udp_multicast echoed our own frames; they were filtered
    assert result["foreign_frames"] == 0 and result["protocol_events"] == []  # ... and never taken as foreign
    assert result["simulator_rc"] == 0


def _body() -> None:
    """Runs inside the namespace: simulator process + master in this process."""
    from hobsync.drivers.base import DriveEvent, DriveSpec, EventKind, Mode, Setpoint
    from hobsync.drivers.cia402 import Cia402Plugin

    spec = f"udp_multicast:{GROUP}"
    events: list[DriveEvent] = []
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
        b.add_listener(events.append)
        c.add_listener(events.append)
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
            "foreign_frames": bus.screen.foreign_frames,  # type: ignore[attr-defined]
            "protocol_events": [e.message for e in events if e.kind is EventKind.PROTOCOL],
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


# -- master death: the drive keeps its own time ------------------------------------------------------

LEAN = os.path.join(os.path.dirname(PROFILE), "hobsync-cia402-csp.toml")
DEATH_NODE = 3
DEATH_CYCLE_S = 0.004
DEATH_SPEED = 15 << 20  #: counts/s: 900 rpm of the 2**20 encoder
DEATH_STOP_S = 0.1  #: stop decelerations speed / 0.1 s, sent every cycle (RPDO2, 0x6085)
POLL_S = 0.005  #: the observer reads 0x606C this often
#: the observer's own latency (its SDO round trip and poll, two processes' scheduling on a
#: loaded machine): added to the bound, not part of it
OBSERVE_SLACK_S = 0.05


@pytest.mark.netns
def test_master_death_the_drive_ramps_to_standstill_on_its_own_clock() -> None:
    """Simulator, master and observer in three processes over udp_multicast.  The master is
    SIGKILLed at speed: no SYNC, no heartbeat any more.  The observer sees EMCY 0x8130 (the
    drive's heartbeat consumer, 0x1016) and 0x606C reaching 0 within speed / decel +
    consumer timeout + 2 periods."""
    r = _in_netns("--death")
    assert r["speed_at_kill"] > 0.95 * DEATH_SPEED
    assert r["emcy_s"] is not None, r
    bound = r["speed_at_kill"] / r["decel"] + r["consumer_s"] + 2 * DEATH_CYCLE_S
    assert r["emcy_s"] <= r["consumer_s"] + OBSERVE_SLACK_S, r
    assert r["standstill_s"] is not None and r["standstill_s"] <= bound + OBSERVE_SLACK_S, (r, bound)
    assert r["emcy_s"] < r["standstill_s"]
    assert r["simulator_rc"] == 0
    print(
        f"master death over udp_multicast: EMCY 0x8130 after {r['emcy_s']:.3f} s, standstill after "
        f"{r['standstill_s']:.3f} s (bound {bound:.3f} s + {OBSERVE_SLACK_S} s observation)"
    )


def _master() -> None:
    """The master process: configure, enable CSP, run at DEATH_SPEED until killed."""
    from hobsync.drivers.base import DriveSpec, Mode, Setpoint
    from hobsync.drivers.cia402 import Cia402Plugin

    bus = Cia402Plugin.create_bus(f"udp_multicast:{GROUP}", {})
    bus.open()
    d = Cia402Plugin.create_drive(DriveSpec("B", DEATH_NODE, LEAN, DEATH_CYCLE_S, {}), bus)
    d.configure()
    owner = object()
    d.claim(owner)
    d.activate(Mode.CSP)
    p = v = 0.0
    start: int | None = None
    told = False
    t_next = time.monotonic()
    for k in itertools.count(1):
        bus.begin_cycle(k, 0.02)
        a = d.read()
        if d.is_enabled:
            start = a.position_counts if start is None else start
            v = min(DEATH_SPEED, v + DEATH_SPEED * DEATH_CYCLE_S / 0.3)
            p += v * DEATH_CYCLE_S
            sp = Setpoint(start + round(p), round(v), stop_decel_counts_per_s2=round(v / DEATH_STOP_S))
            d.write(sp, owner=owner)
            if v == DEATH_SPEED and not told and k % 50 == 0:
                told = True
                print(f"MOVING {round(v / DEATH_STOP_S)}", flush=True)
        bus.end_cycle(k)
        t_next += DEATH_CYCLE_S
        time.sleep(max(0.0, t_next - time.monotonic()))


def _death() -> None:
    """Inside the namespace: simulator and master processes, this one the observer."""
    import canopen

    from hobsync.drivers.cia402 import objects as o
    from hobsync.simulators.cia402 import DEFAULT_EDS

    spec = f"udp_multicast:{GROUP}"
    sim = subprocess.Popen(
        [sys.executable, "-m", "hobsync.simulators.cia402", "--bus", spec, "--node", str(DEATH_NODE)],
        stdout=subprocess.PIPE,
        text=True,
    )
    master = None
    result: dict[str, object] = {}
    try:
        assert sim.stdout is not None
        assert sim.stdout.readline().startswith("READY"), "simulator did not start"
        master = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--master"], stdout=subprocess.PIPE, text=True
        )
        assert master.stdout is not None
        line = master.stdout.readline()
        assert line.startswith("MOVING"), f"master: {line!r}"
        decel = int(line.split()[1])
        net = canopen.Network()
        net.connect(interface="udp_multicast", channel=GROUP)
        node = net.add_node(DEATH_NODE, DEFAULT_EDS)
        emcys: list[tuple[float, int]] = []
        node.emcy.add_callback(lambda e: emcys.append((time.monotonic(), e.code)))
        consumer_s = (node.sdo[o.CONSUMER_HEARTBEAT][1].raw & o.UINT16_MAX) / 1000.0
        speed = node.sdo[o.VELOCITY_ACTUAL].raw
        master.kill()  # SIGKILL: no goodbye, no NMT, nothing
        t_kill = time.monotonic()
        master.wait()
        standstill = None
        while time.monotonic() - t_kill < 5.0:
            v = node.sdo[o.VELOCITY_ACTUAL].raw
            if abs(v) <= 1024:
                standstill = time.monotonic() - t_kill
                break
            time.sleep(POLL_S)
        hb = [t - t_kill for t, code in emcys if code == o.EMCY_HEARTBEAT]
        result = {
            "speed_at_kill": speed,
            "decel": decel,
            "consumer_s": consumer_s,
            "emcy_s": hb[0] if hb else None,
            "standstill_s": standstill,
        }
        net.disconnect()
    finally:
        if master is not None and master.poll() is None:
            master.kill()
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(10)
        except subprocess.TimeoutExpired:
            sim.kill()
    result["simulator_rc"] = sim.wait()
    print(json.dumps(result))


if __name__ == "__main__" and "--body" in sys.argv:
    _body()
if __name__ == "__main__" and "--master" in sys.argv:
    _master()
if __name__ == "__main__" and "--death" in sys.argv:
    _death()
