"""The job's steps as generators: one ``yield`` per control cycle.

Each step works on a :class:`~hobsync.controller.runtime.context.RunContext`: it sets the
leader axes' motions (jerk-limited moves, electronic cams X(Z), Y(Z)), the phase and the
flags, and waits cycle by cycle for its condition; a condition that is not met in time is
an alarm (the synchronized stop).  The runner advances the active generator once per
cycle, after the actuals were read and before the motions are stepped and the
coupling computed.

The job (:func:`job_sequence`): enable the drives (those that offer the CiA 402 homing
mode in homing mode, the others in their cyclic mode); reference (below); swivel A to the
setup angle (an event when the machine has no A axis); approach (Z, Y to the start, then
X to the clearance position); with a tooth-gap sensor measure the phase of the pre-cut
gaps (:mod:`hobsync.controller.runtime.sensors`: C turns slowly past the sensor, hob
stopped, X clear); ramp the hob; engage on the fly (jerk-limited, exact phase; the
tooth-gap phase from ``job.phase_deg`` or from the measurement); wait for "in sync" (fine
window); for each part and cut: radial infeed to depth outside the part, one axial pass
(climb or conventional, up or down, feed per work revolution) with crowning and taper as
X(Z) and diagonal shift as Y(Z); between cuts the hob goes back (retract, return, new
speed) or cuts the other way; hob shift between parts; retract; hob stop (still coupled);
disengage; disable (:mod:`hobsync.controller.runtime.stop`).  The positions come from the
job's plan (:mod:`hobsync.controller.config.plan`).

The coupling is locked (:attr:`~hobsync.controller.runtime.coupling.Coupling.locked`)
whenever the hob may be in the part: from the infeed to the end of the retract.

**Referencing.**  An axis whose drive offers :attr:`~hobsync.drivers.base.Mode.HOMING` (the
CiA 402 homing mode; the method is the drive profile's ``drive.homing_method``, 0x6098) is
homed by its drive: it is enabled in homing mode, the driver starts the search (controlword
bit 4) and the sequence waits, cycle by cycle, for statusword bits 12 + 10 (attained; bit
13 is a homing error, an alarm).  The drive's zero (its home position, 0 counts) is then
the axis's :attr:`~hobsync.controller.runtime.machine.Axis.home` in the machine frame; the
drive is switched to its cyclic mode (deactivate + activate in one cycle: it stays
OPERATION ENABLED, only 0x6060 changes) with the command set to the actual position, and
each homed linear axis moves back onto its home position (a search stops a little past the
switch).  All of it runs through the non-blocking drive interface inside the cycle; no
SDO.  An axis whose drive offers no homing (the Modbus register maps) is referenced at its
present position, and the event log says so.  Soft limits are supervised from then on.
"""

from __future__ import annotations

from collections.abc import Generator
from fractions import Fraction
from pathlib import Path

from hobsync.drivers.base import Lifecycle, Mode

from .context import RunContext
from .coupling import CouplingState
from .machine import Axis
from .monitors import Alarm
from .operate import feed_move, follow_hob_override, hob_speed
from .sensors import ToothGapMeasurement, ToothGapSensor
from .stop import hob_and_table_stop, release_and_disable

#: CiA 402 statusword bits in homing mode (a driver offering Mode.HOMING reports the CiA 402
#: statusword in Actuals.status_bits)
SW_TARGET_REACHED = 1 << 10
SW_HOMING_ATTAINED = 1 << 12
SW_HOMING_ERROR = 1 << 13
TIMEOUT_ENABLE_S = 2.0  #: all drives OPERATION ENABLED within this (simulated) time
#: every homing search attained within this: a table's reference search may take up to one
#: table revolution (the built-in 1:90 table at its 10 rad/s motor search speed: 57 s)
TIMEOUT_HOMING_S = 90.0
TIMEOUT_IN_SYNC_S = 3.0  #: inside the fine window within this after engaging


def job_sequence(ctx: RunContext, sensor: ToothGapSensor | None) -> Generator[None, None, None]:
    """The whole job (see the module docstring): reference if not yet, the prompts, and
    every part from approach to disengage."""
    j = ctx.job
    yield from home(ctx)
    if ctx.mounted_hob != j.hob_file:
        yield from ctx.await_prompt("tool_change", f"mount the hob {Path(j.hob_file).stem}", hob=j.hob_file)
        ctx.mounted_hob = j.hob_file
    yield from swivel(ctx)
    for part in range(j.parts):
        ctx.part = part
        if part > 0:
            yield from ctx.await_prompt(
                "load_part",
                f"unload part {part}, load part {part + 1} of {j.parts}",
                part=part + 1,
                parts=j.parts,
            )
            if ctx.part_hook is not None:
                ctx.part_hook("begin", part)
        if ctx.hob_tracker is not None:
            yield from hob_before_part(ctx)
        yield from one_part(ctx, sensor)
        if part + 1 < j.parts and ctx.part_hook is not None:
            ctx.part_hook("end", part)
    ctx.cut_index = -1
    ctx.completed = True
    yield from release_and_disable(ctx)
    yield  # the cycle that records the phase "done"
    if ctx.part_hook is not None:
        ctx.part_hook("end", j.parts - 1)


def one_part(ctx: RunContext, sensor: ToothGapSensor | None) -> Generator[None, None, None]:
    """One blank: shift, approach, (phase,) hob ramp, engage, the cuts, retract, hob stop,
    disengage.  Its cycle time is kept (``ctx.part_times_s``)."""
    j, plan, ax, mo = ctx.job, ctx.plan, ctx.axes, ctx.motion
    t0 = ctx.t
    part = ctx.part
    if part > 0 and "Y" in ax and ctx.part_y_mm is not None:
        if abs(mo["Y"].p - ctx.part_y_mm) > 1e-9:
            ctx.set_phase("shift")
            mo["Y"].move_to(ctx.t, ctx.part_y_mm)
            y_mm = ctx.part_y_mm
            ctx.event("shift", f"hob shift to Y = {y_mm:.3f} mm for part {part + 1}", y_mm=y_mm)
            yield from ctx.wait_moves("Y")
    elif part > 0 and "Y" in ax and j.shift_between_parts_mm:
        ctx.set_phase("shift")
        y_target = j.hob_shift_mm + part * j.shift_between_parts_mm
        mo["Y"].move_to(ctx.t, y_target)
        ctx.event("shift", f"hob shift to Y = {y_target:.3f} mm for part {part + 1}", y_mm=y_target)
        yield from ctx.wait_moves("Y")
    yield from approach(ctx)
    phase_deg = j.phase_deg
    if sensor is not None:
        ctx.set_phase("measure_phase")
        phase_deg = yield from measure_phase(ctx, sensor)
    ctx.set_phase("ramp_hob")
    ctx.cut_index = 0
    mo["B"].ramp_to(ctx.t, hob_speed(ctx, 0), vmax=plan.hob_vmax_deg_per_s, amax=plan.hob_amax_deg_per_s2)
    yield from ctx.wait_moves("B")
    ctx.set_phase("engage")
    yield from engage(ctx, phase_deg)
    z_at = mo["Z"].p
    for i in range(len(j.cuts)):
        yield from cut(ctx, i, z_at)
        z_at = mo["Z"].p
    yield from retract(ctx)
    yield from hob_and_table_stop(ctx, f"part {part + 1} of {j.parts} done", disable=False)
    ctx.part_times_s.append(ctx.t - t0)
    ctx.event(
        "part_done",
        f"part {part + 1} of {j.parts}: cycle time {ctx.t - t0:.2f} s",
        part=part + 1,
        cycle_time_s=ctx.t - t0,
    )
    if ctx.hob_tracker is not None:
        hob_after_part(ctx)


def hob_before_part(ctx: RunContext) -> Generator[None, None, None]:
    """Before a part, with a hob state (:mod:`hobsync.controller.shop.tracker`): the life
    limit (a ``hob_life`` prompt; unattended: an alarm, the job stops), then the start Y of
    the ``[shift]`` strategy (``plan.next_part_y``) and, at the end of the usable length,
    the wrap to its start (``at_end = "stop"``: a ``hob_shift_end`` prompt first;
    unattended: an alarm)."""
    tracker, plan = ctx.hob_tracker, ctx.plan
    life = tracker.life_reached()
    if life is not None:
        text = life.pop("text")
        if ctx.unattended:
            ctx.alarm_next_cycle(Alarm("hob_life", text + " (unattended: the job stops)", stop=True))
            yield
            return
        yield from ctx.await_prompt("hob_life", text, **life)
    if plan.shift is None:
        return
    if ctx.part == 0:
        assert ctx.hob_first is not None
        y, on, wrapped = ctx.hob_first
    else:
        assert ctx.part_y_mm is not None
        y, on, wrapped = plan.next_part_y(ctx.part_y_mm + plan.part_walk_mm(), ctx.parts_on_position + 1)
    if wrapped:
        lo, hi = plan.shift_window_mm()
        text = f"hob shift at the end of the usable length [{lo:.3f}, {hi:.3f}] mm: back to Y = {y:.3f} mm"
        if plan.shift.at_end == "stop":
            if ctx.unattended:
                ctx.alarm_next_cycle(Alarm("hob_shift_end", text + " needs the operator (unattended: stop)"))
                yield
                return
            yield from ctx.await_prompt("hob_shift_end", text + ": confirm", y_mm=round(y, 4))
        ctx.event("shift_wrapped", text, y_mm=y)
    ctx.part_y_mm, ctx.parts_on_position = y, on


def hob_after_part(ctx: RunContext) -> None:
    """After a finished part: the hob state written (the end Y of the strategy, the part
    and its cutting path)."""
    plan, mo = ctx.plan, ctx.motion
    if ctx.part_y_mm is not None:
        y_end: float | None = ctx.part_y_mm + plan.part_walk_mm()
    else:
        y_end = mo["Y"].p if "Y" in mo else None
    path = ctx.hob_tracker.part_done(y_end, ctx.parts_on_position + 1)
    s = ctx.hob_tracker.state
    ctx.event(
        "hob_state",
        f"hob {s.hob}: {s.parts_since_sharpening} parts, {s.cut_path_m:.1f} m since sharpening"
        + (f", Y {y_end:.3f} mm" if y_end is not None else "")
        + f" ({path})",
        parts_since_sharpening=s.parts_since_sharpening,
        cut_path_m=s.cut_path_m,
        y_end_mm=y_end,
    )


def home(ctx: RunContext) -> Generator[None, None, None]:
    """Enable the drives and reference the axes, unless they are referenced already (then
    the drives are enabled in their cyclic modes)."""
    if ctx.limits_armed:
        yield from enable_cyclic(ctx)
        return
    if not ctx.x_retracted:
        yield from retract_x_first(ctx)
    homing = yield from enable(ctx)
    ctx.set_phase("reference")
    yield from reference(ctx, homing)


def retract_x_first(ctx: RunContext) -> Generator[None, None, None]:
    """After a reset with the hob possibly in the part (an emergency stop in the cut): X
    alone, on its frame from before the stop, moves out to clearance while every other
    drive stays off (the hob and the table stand in mesh: a radial retract pulls the hob's
    teeth out of the gaps they stand in).  Then referencing goes on as usual."""
    x = ctx.axes["X"]
    ctx.set_phase("enable")
    ctx.event(
        "retract", f"the hob may be in the part: X retracts to {ctx.plan.x_clear:.3f} mm first", axis="X"
    )
    ctx.motion["X"].reset(x.act)
    x.mode = ctx.cyclic_mode.get("X", x.mode)
    x.drive.activate(x.mode)
    yield from ctx.wait(lambda: x.drive.is_enabled, TIMEOUT_ENABLE_S, "enable X")
    ctx.set_phase("retract")
    ctx.motion["X"].move_to(ctx.t, max(ctx.plan.x_clear, x.act))
    yield from ctx.wait_moves("X")
    ctx.x_retracted = True
    x.drive.deactivate()
    yield


def enable_cyclic(ctx: RunContext) -> Generator[None, None, None]:
    """Drives of referenced axes back on, in their cyclic modes, holding where they are."""
    ax = ctx.axes
    ctx.set_phase("enable")
    for a in ax.values():
        ctx.motion[a.letter].reset(a.act)
        if not a.drive.is_enabled:
            if a.drive.state is Lifecycle.ACTIVE:
                a.drive.deactivate()
            a.mode = ctx.cyclic_mode[a.letter]
            a.drive.activate(a.mode)
    yield from ctx.wait(
        lambda: all(a.drive.is_enabled for a in ax.values()), TIMEOUT_ENABLE_S, "enable every drive"
    )


def enable(ctx: RunContext) -> Generator[None, None, list[Axis]]:
    """Enable every drive (homing drives in homing mode); returns the homing axes."""
    ax = ctx.axes
    ctx.set_phase("enable")
    homing = [a for a in ax.values() if Mode.HOMING in a.drive.capabilities.modes]
    for a in ax.values():
        ctx.motion[a.letter].reset(a.act)
    for a in homing:
        a.mode = Mode.HOMING
    for a in ax.values():
        a.drive.activate(a.mode)
    yield from ctx.wait(
        lambda: all(a.drive.is_enabled for a in ax.values()), TIMEOUT_ENABLE_S, "enable every drive"
    )
    return homing


def swivel(ctx: RunContext) -> Generator[None, None, None]:
    ctx.set_phase("swivel")
    swivel_deg = ctx.plan.swivel_deg
    if "A" in ctx.axes:
        ctx.motion["A"].move_to(ctx.t, swivel_deg)
        yield from ctx.wait_moves("A")
    elif ctx.swivel_set_deg != swivel_deg:
        yield from ctx.await_prompt(
            "swivel",
            f"set the swivel A to {swivel_deg:.4f} deg by hand (the machine has no A axis)",
            A_deg=round(swivel_deg, 4),
        )
        ctx.swivel_set_deg = swivel_deg


def approach(ctx: RunContext) -> Generator[None, None, None]:
    """Z, Y to the start first (X is retracted), then X to the clearance position."""
    ctx.set_phase("approach")
    mo = ctx.motion
    z0, _ = ctx.plan.z_ends(0)
    if "Y" in ctx.axes and ctx.part == 0:
        mo["Y"].move_to(ctx.t, ctx.job.hob_shift_mm if ctx.part_y_mm is None else ctx.part_y_mm)
    yield from feed_move(ctx, "Z", z0, mo["Z"].vmax)
    yield from ctx.wait_moves(*(x for x in ("Z", "Y") if x in ctx.axes))
    yield from feed_move(ctx, "X", ctx.plan.x_clear, mo["X"].vmax)


def retract(ctx: RunContext) -> Generator[None, None, None]:
    """X back to clearance, coupled (the hob may be in the part until it is there)."""
    ctx.coupling.locked = True
    ctx.set_phase("retract")
    ctx.motion["X"].move_to(ctx.t, ctx.plan.x_clear)
    yield from ctx.wait_moves("X")
    ctx.coupling.locked = False


def reference(ctx: RunContext, homing: list[Axis]) -> Generator[None, None, None]:
    """Home the axes in ``homing`` through their drives' homing mode, reference the
    others at their present position; see the module docstring."""
    ax, mo = ctx.axes, ctx.motion
    if homing:
        ctx.event(
            "homing", "homing " + ", ".join(a.letter for a in homing) + " through the drives' homing mode"
        )
        yield from ctx.wait(lambda: _homing_done(ctx, homing), TIMEOUT_HOMING_S, "homing")
        for a in homing:
            a.set_homed_frame()
            ctx.referenced.add(a.letter)
            a.drive.deactivate()  # stays OPERATION ENABLED: only the mode changes
            a.mode = ctx.cyclic_mode[a.letter]
            a.drive.activate(a.mode)
            mo[a.letter].reset(a.act)
            ctx.homed.append(a.letter)
            ctx.event(
                "reference",
                f"axis {a.letter} homed by its drive (homing mode): the drive's zero is "
                f"{a.home:g} {a.config.unit}, now at {a.act:.4f} {a.config.unit}; switched to {a.mode.name}",
                axis=a.letter,
                homed=True,
                position=a.act,
            )
    homing_letters = {a.letter for a in homing}
    for a in ax.values():
        if a.letter in homing_letters:
            continue
        a.reference()
        ctx.referenced.add(a.letter)
        mo[a.letter].reset(a.home)
        ctx.event(
            "reference",
            f"axis {a.letter} referenced at its present position = {a.home:g} "
            f"{a.config.unit}: its drive ({a.drive.driver_name}) offers no homing mode",
            axis=a.letter,
            homed=False,
        )
    yield
    if homing:
        yield from ctx.wait(
            lambda: all(a.drive.is_enabled for a in ax.values()), TIMEOUT_ENABLE_S, "cyclic mode after homing"
        )
        back = [a.letter for a in homing if not a.rotary]
        for letter in back:
            mo[letter].move_to(ctx.t, ax[letter].home)
        yield from ctx.wait_moves(*back)
    ctx.limits_armed = True


def _homing_done(ctx: RunContext, homing: list[Axis]) -> bool:
    """Every search attained (CiA 402 statusword bits 12 + 10 in homing mode); a homing
    error (bit 13) is an alarm."""
    done = True
    for a in homing:
        sw = a.actuals.status_bits if a.actuals is not None else 0
        if not a.drive.is_enabled:
            done = False
        elif sw & SW_HOMING_ERROR:
            ctx.alarm_next_cycle(Alarm("homing", "the drive reports a homing error", a.letter))
            done = False
        elif not (sw & SW_HOMING_ATTAINED and sw & SW_TARGET_REACHED):
            done = False
    return done


def measure_phase(ctx: RunContext, sensor: ToothGapSensor) -> Generator[None, None, float | None]:
    """The measuring move (:mod:`hobsync.controller.runtime.sensors`): C turns slowly past
    the sensor, hob stopped and X clear; returns the measured tooth-gap phase, deg (None
    after an alarm)."""
    c, cm = ctx.axes["C"], ctx.motion["C"]
    pitch = 360.0 / ctx.job.gear.teeth
    meas = ToothGapMeasurement(pitch, sensor.gaps)
    travel = (sensor.gaps + 1.5) * pitch  # from any start: `gaps` whole gaps and a margin
    cm.move_to(ctx.t, cm.p + travel, vmax=sensor.speed_deg_per_s)
    ctx.event(
        "measure_phase",
        f"tooth-gap sensor: C turns up to {travel:.3f} deg at {sensor.speed_deg_per_s:g} deg/s, "
        f"hob stopped, X at {ctx.axes['X'].act:.3f} mm",
    )
    while True:
        meas.add(c.act, sensor.sample(c.act))
        if meas.complete or cm.done(ctx.t):
            break
        yield
    if not cm.done(ctx.t):
        cm.ramp_to(ctx.t, 0.0)
    yield from ctx.wait_moves("C")
    problems = meas.problems()
    if problems:
        ctx.alarm_next_cycle(Alarm("phase_sensor", "tooth-gap measurement: " + "; ".join(problems), "C"))
        yield
        return None
    phase = meas.phase_deg(sensor.offset_deg)
    ctx.phase_measured_deg = phase
    ctx.event(
        "phase_measured",
        f"tooth-gap phase {phase:.5f} deg from {len(meas.gaps)} gaps (offset {sensor.offset_deg:g} deg)",
        phase_deg=phase,
        gap_centres_deg=[g.centre_deg for g in meas.gaps],
        gap_widths_deg=[g.width_deg for g in meas.gaps],
    )
    return phase


def engage(ctx: RunContext, phase_deg: float | None) -> Generator[None, None, None]:
    """Engage on the fly: the coupling is started inside the next cycle's command step,
    with that cycle's leader commands (so the table command is continuous).
    ``phase_deg``: the tooth-gap phase to engage onto (None: the nearest phase)."""
    c = ctx.axes["C"]
    phase = None
    if phase_deg is not None:
        phase = Fraction(phase_deg) * Fraction(c.scale.counts_per_unit) / 360 * c.scale.direction
    ctx.engage_request = phase if phase is not None else False
    yield
    dur = ctx.engage_duration_s
    ctx.event("engage", f"synchronising onto the hob: {dur:.3f} s", phase_deg=phase_deg)
    yield from ctx.wait(lambda: ctx.coupling.state is CouplingState.ENGAGED, dur + 1.0, "synchronisation")
    ctx.phase_obtained_deg = ctx.phase_deg()
    ctx.event("engaged", "table coupled", phase_deg=ctx.phase_obtained_deg)
    yield from ctx.wait(lambda: ctx.monitors.in_sync, TIMEOUT_IN_SYNC_S, "sync error inside the fine window")


def cut(ctx: RunContext, i: int, z_at: float) -> Generator[None, None, None]:
    """One cut: back to its start outside the part when needed, hob speed, infeed, the
    axial pass with X(Z) and Y(Z)."""
    j, plan = ctx.job, ctx.plan
    mo, ax = ctx.motion, ctx.axes
    c = j.cuts[i]
    ctx.cut_index = i
    z_start, z_end = plan.z_ends(i)
    ctx.event(
        "cut",
        f"cut {i + 1}/{len(j.cuts)} {c.name}: depth {plan.depth_mm(i):g} mm, "
        f"{c.feed_mm_per_rev:g} mm/rev, {c.hob_speed_rpm:g} rpm, {c.method.value}, "
        f"feed {c.feed_direction.value}",
    )
    if abs(z_at - z_start) > 1e-6:
        yield from retract(ctx)
        ctx.set_phase("return")
        yield from feed_move(ctx, "Z", z_start, mo["Z"].vmax)
    v_hob = hob_speed(ctx, i)
    if abs(mo["B"].v - v_hob) > 1e-9:
        ctx.set_phase("ramp_hob")
        mo["B"].ramp_to(ctx.t, v_hob, vmax=plan.hob_vmax_deg_per_s, amax=plan.hob_amax_deg_per_s2)
        yield from ctx.wait_moves("B")
    hob_watch = follow_hob_override(ctx, plan.hob_velocity(i))
    # infeed
    ctx.coupling.locked = True
    ctx.set_phase("infeed")
    x_depth = plan.x_depth(i)
    yield from feed_move(ctx, "X", plan.x_profile(x_depth, z_start), mo["X"].vmax, each_cycle=hob_watch)
    # the axial pass, with X(Z) and Y(Z)
    ctx.set_phase("cut")
    length = abs(z_end - z_start)
    mo["X"].follow(lambda: plan.x_profile(x_depth, mo["Z"].p))
    k = plan.shift_per_feed(i)
    if "Y" in ax and k:
        y0 = mo["Y"].p
        mo["Y"].follow(lambda: y0 + k * (mo["Z"].p - z_start))

    def progress() -> None:
        hob_watch()
        ctx.face_fraction = min(abs(mo["Z"].p - z_start) / length, 1.0)
        ctx.time_left_s = plan.time_left_s(ctx.part, i, ctx.face_fraction)

    yield from feed_move(
        ctx, "Z", z_end, plan.feed_mm_per_s(i), per_hob_rev_of=plan.hob_velocity(i), each_cycle=progress
    )
    ctx.face_fraction = 1.0
    mo["X"].reset(mo["X"].p)
    if "Y" in ax:
        mo["Y"].reset(mo["Y"].p)
    yield
