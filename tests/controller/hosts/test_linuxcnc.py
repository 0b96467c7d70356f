"""LinuxCNC integration under a real HAL (linuxcnc-uspace): ``hobsync hal`` loaded by the shipped
sample configuration with ``halcmd -f``, driven and read with ``halcmd`` (the stock client),
and the realtime ``hobsync_egb`` component compiled with ``halcompile`` and run in a 1 ms
servo thread.

Each HAL session runs in its own IPC, PID and mount namespace (``unshare``), entered with
``nsenter`` for every ``halcmd``, so that two sessions never meet (docs/linuxcnc.md).  The
machine is the runtime tests' simulated 5-axis machine on the simulated clock paced to the
wall clock; the job is the short spur job (about 8 s of cut).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import pytest

from hobsync.controller.hosts.linuxcnc.pins import HOST_ESTOP, HOST_WATCHDOG, STATE_CODES, ratio_params
from hobsync.controller.kinematics.egb import wrap_int32
from tests.helpers.runtime import DATA
from tests.helpers.service import ROOT

CONFIG = ROOT / "controller" / "hosts" / "linuxcnc" / "config"
REALTIME = Path("/usr/lib/linuxcnc/realtime")
MODULES = Path("/usr/lib/linuxcnc/modules")
TIMEOUT_CMD_S = 60.0
FINE_UM = 2.0  #: the test machine's [monitor] sync_fine_um


def _missing() -> str | None:
    for tool in ("halrun", "halcmd", "unshare", "nsenter"):
        if shutil.which(tool) is None:
            return f"{tool} is missing (apt-get install linuxcnc-uspace; .ci/run does)"
    if not REALTIME.is_file():
        return f"{REALTIME} is missing (linuxcnc-uspace)"
    try:
        import hal  # noqa: F401
    except ImportError:
        return "the LinuxCNC 'hal' module is not importable by this interpreter (.ci/run links it)"
    return None


if _missing() is not None and os.environ.get("CI"):
    # CI installs LinuxCNC (.ci/run): there a missing piece is a failure, not a skip
    raise RuntimeError(f"CI needs LinuxCNC for the HAL tests: {_missing()}")
pytestmark = pytest.mark.skipif(_missing() is not None, reason=str(_missing()))


class HalSession:
    """``realtime start`` in a namespace of its own; :meth:`cmd` runs halcmd in it."""

    def __init__(self) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="hobsync-hal-", dir="/tmp"))
        self.dir.chmod(0o1777)  # rtapi_app runs as uid 65534
        bin_dir = str(Path(sys.executable).parent)
        self.env = dict(
            os.environ,
            RTAPI_UID="65534",
            RTAPI_FIFO_PATH=str(self.dir / "rtapi.sock"),
            PATH=f"{bin_dir}:{os.environ.get('PATH', '')}",
            PYTHONUNBUFFERED="1",
        )
        ready = self.dir / "ready"
        script = (
            f"'{REALTIME}' start > '{self.dir}/realtime.log' 2>&1 && touch '{ready}'; "
            "while :; do sleep 1; done"
        )
        self.proc = subprocess.Popen(
            ["unshare", "--ipc", "--pid", "--fork", "--mount-proc", "--kill-child", "bash", "-c", script],
            env=self.env,
            start_new_session=True,
        )
        t_end = time.monotonic() + TIMEOUT_CMD_S
        while not ready.exists():
            assert self.proc.poll() is None and time.monotonic() < t_end, "realtime start failed"
            time.sleep(0.05)
        children = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text().split()
        self.inner = children[0]  #: the namespace's pid 1 (bash), as seen from here
        self.log = self.dir / "halcmd.log"

    def cmd(self, *args: str, check: bool = True) -> str:
        """``halcmd ARGS`` in the session (output captured: no component is started)."""
        r = subprocess.run(
            ["nsenter", "-t", self.inner, "-i", "-p", "-m", "halcmd", *args],
            env=self.env, capture_output=True, text=True, timeout=TIMEOUT_CMD_S,
        )  # fmt: skip
        if check:
            assert r.returncode == 0, f"halcmd {' '.join(args)}: {r.stdout}{r.stderr}"
        return r.stdout.strip()

    def run_file(self, *args: str) -> None:
        """``halcmd ARGS -f FILE``: its output (and that of the components it starts) to a file."""
        with open(self.log, "ab") as out:
            r = subprocess.run(
                ["nsenter", "-t", self.inner, "-i", "-p", "-m", "halcmd", *args],
                env=self.env, stdout=out, stderr=subprocess.STDOUT, timeout=TIMEOUT_CMD_S, cwd=self.dir,
            )  # fmt: skip
        assert r.returncode == 0, self.log.read_text(errors="replace")

    def get(self, name: str) -> str:
        return self.cmd("-s", "getp", name)

    def num(self, name: str) -> float:
        v = self.get(name)
        return float(int(v, 0)) if v.startswith("0x") else float(v)

    def bit(self, name: str) -> bool:
        return self.get(name) == "TRUE"

    def pulse(self, signal: str) -> None:
        """A rising edge on a signal, held long enough for a 5 ms component to see it."""
        self.cmd("sets", signal, "1")
        time.sleep(0.05)
        self.cmd("sets", signal, "0")

    def wait(self, cond, what: str, timeout_s: float = 90.0, poll_s: float = 0.05):  # type: ignore[no-untyped-def]
        t_end = time.monotonic() + timeout_s
        while True:
            v = cond()
            if v:
                return v
            assert time.monotonic() < t_end, f"timed out waiting for {what}; log:\n{self.output()}"
            time.sleep(poll_s)

    def output(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def close(self) -> None:
        try:
            for args in (("stop",), ("unload", "all")):
                self.cmd(*args, check=False)
            subprocess.run(
                ["nsenter", "-t", self.inner, "-i", "-p", "-m", str(REALTIME), "stop"],
                env=self.env, capture_output=True, timeout=TIMEOUT_CMD_S,
            )  # fmt: skip
        finally:  # the namespace's pid 1 ignores SIGTERM: SIGKILL ends it and all in it
            os.kill(int(self.inner), signal.SIGKILL)
            self.proc.wait(timeout=30)
            shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="module")
def hobsync_hal():
    s = HalSession()
    ini = s.dir / "test.ini"
    ini.write_text(
        f"[HOBSYNC]\nMACHINE = {DATA / 'test-5axis-sim.toml'}\nJOBS = {DATA / 'spur.toml'}\n"
        f"PERIOD_MS = 5\nRECORDS = {s.dir}\n[EMCMOT]\nSERVO_PERIOD = 1000000\n",
        encoding="utf-8",
    )
    try:
        s.run_file("-i", str(ini), "-f", str(CONFIG / "hobsync-sim.hal"))
        yield s
    finally:
        s.close()


def _state(s: HalSession) -> int:
    return int(s.get("hobsync.state"))


def _run_to_coupled(s: HalSession, samples: list[tuple[int, bool, float]]) -> None:
    """Cycle start, confirm every prompt, until the job cuts coupled."""
    s.pulse("start-request")

    def cutting() -> bool:
        st = _state(s)
        if st == STATE_CODES["awaiting"]:
            s.pulse("hobsync-confirm")
        samples.append((st, s.bit("hobsync.coupled"), s.num("hobsync.sync-error-um")))
        return st == STATE_CODES["running"] and samples[-1][1]

    s.wait(cutting, "the job to cut coupled")


def test_sample_config_loads_and_the_pins_update(hobsync_hal: HalSession) -> None:
    s = hobsync_hal
    assert _state(s) in (STATE_CODES["idle"], STATE_CODES["ready"])
    assert s.wait(lambda: s.bit("hobsync.watchdog-ok"), "the watchdog to be ok")
    n0 = s.num("hobsync.updates")
    time.sleep(0.3)
    assert s.num("hobsync.updates") > n0  # the component's loop writes its pins
    assert s.num("hobsync.feed-override") == 1.0 and not s.bit("hobsync.fault")
    assert "component hobsync ready" in s.output()


def test_a_job_through_cycle_start_feed_hold_and_confirm(hobsync_hal: HalSession) -> None:
    s = hobsync_hal
    refused = s.num("hobsync.refused")
    s.pulse("hobsync-confirm")  # nothing waits: refused, counted, logged
    s.wait(lambda: s.num("hobsync.refused") == refused + 1, "the refused confirm")
    samples: list[tuple[int, bool, float]] = []
    _run_to_coupled(s, samples)
    assert STATE_CODES["awaiting"] in {st for st, _c, _e in samples}  # the hob mount / swivel prompts
    s.pulse("feed-hold")
    s.wait(lambda: _state(s) == STATE_CODES["hold"], "the feed hold")
    z = s.num("hobsync.pos-z-mm")
    time.sleep(0.5)
    assert abs(s.num("hobsync.pos-z-mm") - z) < 0.05  # Z stands (on its ramp)
    assert s.bit("hobsync.coupled") and s.num("hobsync.hob-rpm") > 100  # the hob turns, coupled
    s.pulse("start-request")  # cycle start in hold: resume
    s.wait(lambda: _state(s) == STATE_CODES["running"], "the resume")

    def done() -> bool:
        st = _state(s)
        samples.append((st, s.bit("hobsync.coupled"), s.num("hobsync.sync-error-um")))
        return st == STATE_CODES["ready"]

    s.wait(done, "the end of the job")
    errs = [abs(e) for st, coupled, e in samples if coupled and st == STATE_CODES["running"]]
    assert len(errs) > 20 and sorted(errs)[len(errs) // 2] <= FINE_UM  # median in the fine window
    assert "result: job completed" in s.output()
    assert s.num("hobsync.progress") == pytest.approx(1.0)


def test_a_stalled_watchdog_is_the_synchronized_stop(hobsync_hal: HalSession) -> None:
    s = hobsync_hal
    _run_to_coupled(s, [])
    s.cmd("sets", "host-alive", "0")  # the host stalls: the watchdog stops toggling
    try:
        s.wait(lambda: not s.bit("hobsync.watchdog-ok"), "the watchdog to time out", timeout_s=5.0)
        seen = s.wait(lambda: _state(s) in (STATE_CODES["stopping"], STATE_CODES["ready"]) and _state(s),
                      "the stop", timeout_s=10.0)
        assert seen in (STATE_CODES["stopping"], STATE_CODES["ready"])
        s.wait(lambda: _state(s) == STATE_CODES["ready"], "the stop to end", timeout_s=60.0)
        assert int(s.get("hobsync.fault-code")) == HOST_WATCHDOG and not s.bit("hobsync.coupled")
        assert "watchdog-in did not toggle" in s.output()
        refused = s.num("hobsync.refused")
        s.pulse("start-request")  # no cycle start without the host's watchdog
        s.wait(lambda: s.num("hobsync.refused") == refused + 1, "the refused cycle start")
        assert _state(s) == STATE_CODES["ready"]
    finally:
        s.cmd("sets", "host-alive", "1")
    s.wait(lambda: s.bit("hobsync.watchdog-ok"), "the watchdog back")


def test_estop_ok_falling_is_the_emergency_stop(hobsync_hal: HalSession) -> None:
    s = hobsync_hal
    s.cmd("sets", "estop-ok", "0")
    s.wait(lambda: _state(s) == STATE_CODES["estop"], "the estop")
    assert s.bit("hobsync.fault") and int(s.get("hobsync.fault-code")) == HOST_ESTOP
    refused = s.num("hobsync.refused")
    s.pulse("hobsync-reset")  # refused while estop-ok is false
    s.wait(lambda: s.num("hobsync.refused") == refused + 1, "the refused reset")
    assert _state(s) == STATE_CODES["estop"]
    s.cmd("sets", "estop-ok", "1")
    s.pulse("hobsync-reset")
    s.wait(lambda: _state(s) == STATE_CODES["idle"], "the reset")
    assert not s.bit("hobsync.fault") and int(s.get("hobsync.fault-code")) == 0


@pytest.mark.parametrize(
    "args, option",
    [
        (["--jobs", ","], "--jobs"),
        (["--machine", "no-such-machine"], "no-such-machine"),
        (["--jobs", "example-quick", "--machine", str(DATA / "test-5axis-sim.toml")], "job.machine"),
        (["--job-list", "/nonexistent/jobs.txt"], "--job-list"),
        (["--period-ms", "0.1"], "--period-ms"),
    ],
)
def test_bad_arguments_exit_2_before_anything_opens(args: list[str], option: str, tmp_path: Path) -> None:
    # no HAL session here: an argument that got past the checks would fail on HAL instead
    r = subprocess.run(
        [sys.executable, "-m", "hobsync.controller", "hal", *args],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 2, r.stdout + r.stderr
    assert option in r.stderr and "Traceback" not in r.stderr and "HAL" not in r.stderr


RAMP_COMP = """component hobsync_test_ramp "test source: B, Y, Z counts that step each period, then stand";
pin out s32 b; pin out s32 y; pin out s32 z;
pin out u32 n; pin out bit done;
param rw s32 step_b; param rw s32 step_y; param rw s32 step_z; param rw u32 target;
function _ nofp; license "Apache-2.0";
;;
FUNCTION(_) {
    if (n < target) {
        b = (rtapi_s32)((rtapi_u32)b + (rtapi_u32)step_b);
        y = (rtapi_s32)((rtapi_u32)y + (rtapi_u32)step_y);
        z = (rtapi_s32)((rtapi_u32)z + (rtapi_u32)step_z);
        n++;
    }
    done = n >= target;
}
"""


@pytest.fixture(scope="module")
def egb_session():
    if not os.access(MODULES, os.W_OK):
        if os.environ.get("CI"):
            raise RuntimeError(f"{MODULES} is not writable: CI runs as root for halcompile --install")
        pytest.skip(f"{MODULES} is not writable: halcompile --install needs it (CI runs as root)")
    build = Path(tempfile.mkdtemp(prefix="hobsync-comp-"))
    try:
        shutil.copy(CONFIG / "hobsync_egb.comp", build)
        (build / "hobsync_test_ramp.comp").write_text(RAMP_COMP, encoding="utf-8")
        for comp in ("hobsync_egb.comp", "hobsync_test_ramp.comp"):
            r = subprocess.run(["halcompile", "--install", comp], cwd=build, capture_output=True, text=True,
                               timeout=120)
            assert r.returncode == 0, r.stdout + r.stderr
    finally:
        shutil.rmtree(build, ignore_errors=True)
    s = HalSession()
    try:
        yield s
    finally:
        s.close()


def test_egb_comp_is_the_exact_fraction_with_no_drift(egb_session: HalSession) -> None:
    s = egb_session
    kb = Fraction(-7, 3)  # C counts per B count
    ky_num, ky_den, _ = ratio_params(Fraction(0.01234567891234))  # not exact in s32/u32: nearest
    kz_num, kz_den, _ = ratio_params(Fraction(-1.0471975511965976))
    steps = {"b": 1_000_003, "y": 13, "z": -777}  # B wraps s32 about every 2150 periods
    c0 = 123_457
    hal = s.dir / "egb.hal"
    hal.write_text(
        "loadrt threads name1=servo period1=1000000\nloadrt hobsync_test_ramp\nloadrt hobsync_egb\n"
        "addf hobsync-test-ramp.0 servo\naddf hobsync-egb.0 servo\n"
        + "".join(f"net {a} hobsync-test-ramp.0.{a} => hobsync-egb.0.{a}-counts\n" for a in "byz")
        + "".join(f"setp hobsync-test-ramp.0.step-{a} {v}\n" for a, v in steps.items())
        + f"setp hobsync-egb.0.kb-num {kb.numerator}\nsetp hobsync-egb.0.kb-den {kb.denominator}\n"
        f"setp hobsync-egb.0.ky-num {ky_num}\nsetp hobsync-egb.0.ky-den {ky_den}\n"
        f"setp hobsync-egb.0.kz-num {kz_num}\nsetp hobsync-egb.0.kz-den {kz_den}\n"
        f"setp hobsync-egb.0.c-start {c0}\nsetp hobsync-egb.0.c-scale 1000\n"
        "setp hobsync-egb.0.enable 1\nstart\n",
        encoding="utf-8",
    )
    s.run_file("-f", str(hal))
    s.wait(lambda: s.bit("hobsync-egb.0.engaged"), "the engage")
    ky, kz = Fraction(ky_num, ky_den), Fraction(kz_num, kz_den)
    for target in (1, 977, 4000, 12000):
        s.cmd("setp", "hobsync-test-ramp.0.target", str(target))
        s.wait(lambda: s.bit("hobsync-test-ramp.0.done"), f"{target} periods", timeout_s=120.0)
        n = int(s.num("hobsync-test-ramp.0.n"))
        assert n == target
        exact = c0 + kb * steps["b"] * n + ky * steps["y"] * n + kz * steps["z"] * n
        want = (2 * exact.numerator + exact.denominator) // (2 * exact.denominator)  # floor(x + 1/2)
        assert int(s.get("hobsync-egb.0.b-counts")) == wrap_int32(steps["b"] * n)  # the counts wrapped
        assert int(s.get("hobsync-egb.0.c-counts")) == wrap_int32(want), target
        assert s.num("hobsync-egb.0.c-pos") == pytest.approx(want / 1000, rel=1e-6)  # getp prints 7 digits
        assert not s.bit("hobsync-egb.0.error")
    # disengaged it follows c-start; a zero denominator refuses to engage
    s.cmd("setp", "hobsync-egb.0.enable", "0")
    s.wait(lambda: int(s.get("hobsync-egb.0.c-counts")) == c0, "the disengage")
    s.cmd("setp", "hobsync-egb.0.kb-den", "0")
    s.cmd("setp", "hobsync-egb.0.enable", "1")
    s.wait(lambda: s.bit("hobsync-egb.0.error"), "the refused engage")
    assert not s.bit("hobsync-egb.0.engaged")


def test_ratio_params_fit_s32_u32() -> None:
    assert ratio_params(Fraction(-7, 3)) == (-7, 3, True)
    num, den, exact = ratio_params(Fraction(0.1))
    assert not exact and den <= 2**32 - 1 and abs(Fraction(num, den) / Fraction(0.1) - 1) < Fraction(1, 2**52)
    num, den, _ = ratio_params(Fraction(5_000_000_000, 3))  # a large ratio: fewer denominator bits
    assert abs(num) < 2**31 and abs(Fraction(num, den) - Fraction(5_000_000_000, 3)) < 1
