"""Profiles: gears, hobs, machines and jobs as TOML data, validated strictly.

A profile is found by built-in name (``profiles/<kind>/<name>.toml`` inside the
installed package) or by a path relative to the file that names it; a profile may
``extends`` another of the same kind (:mod:`hobsync.controller.config.loader`).

Validation runs before anything is computed or moved and reports *every* problem with
its file, ``table.key`` and rule in one :class:`~hobsync.controller.errors.ProfileError`:
each key against its declaration (:mod:`hobsync.controller.config.keys`), the references,
the drive profiles (each by its own protocol's loader, found through the driver's entry
point), the mesh (Theorem A, the base pitch) and, for a job, everything the machine
must be able to do (:mod:`hobsync.controller.config.rules`).  So ``hobsync check`` refuses
exactly what ``hobsync run`` would refuse for profile reasons.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path
from typing import Any

from hobsync.controller.errors import DriverLoadError, KinematicsError, Problem, ProfileError
from hobsync.controller.kinematics.helicoid import Gear, Hand, Hob
from hobsync.controller.kinematics.hobbing import FeedDirection, Method, hobbing_relation
from hobsync.drivers import registry

from .collector import Collector, read_toml
from .keys import (
    AXIS_KEYS,
    BUS_KEYS,
    CROWNING_KEYS,
    CUT_KEYS,
    CUT_SPEED_KEYS,
    DIAGONAL_KEYS,
    GEAR_KEYS,
    HELICAL_KEYS,
    HOB_KEYS,
    HOB_SIZE_KEYS,
    JOB_KEYS,
    MACHINE_KEYS,
    MONITOR_KEYS,
    OVERRIDE_KEYS,
    PROBE_KEYS,
    SHIFT_KEYS,
    TAPER_KEYS,
)
from .loader import Loader, builtin_dir, builtin_profiles, display
from .model import (
    AXIS_LETTERS,
    DEFAULT_SIM_MODEL,
    REQUIRED_AXES,
    ROTARY_AXES,
    AxisConfig,
    BusConfig,
    Cut,
    Job,
    Machine,
)
from .plan import MAX_TARGET_DX_MODULES, DrawingTarget, JobPlan, ShiftStrategy

#: a hob's stated lead angle may differ from asin(z0 m_n / d0) by this much (catalogues round to 1')
LEAD_ANGLE_TOL_DEG = 1.0 / 60.0


# -- gear and hob -------------------------------------------------------------------------
def gear_from(disp: str, doc: dict[str, Any], lo: Loader) -> Gear | None:
    """A :class:`Gear` from a document with a ``[gear]`` table (problems go to ``lo``)."""
    c = lo.collector(disp)
    c.tables(doc, {"gear"}, {"gear"})
    n = len(c)
    v = c.validate("gear", doc.get("gear", {}), GEAR_KEYS)
    if len(c) > n or "gear" not in doc:
        return None
    if v["helix_angle_deg"] < 0:
        c.add("gear.helix_angle_deg", "must be >= 0; give the hand with gear.hand")
        return None
    missing = [k for k in HELICAL_KEYS if v[k] is None]
    if v["helix_angle_deg"] != 0 and missing:
        for k in missing:
            c.add(f"gear.{k}", f"required for a helical gear (helix_angle_deg {v['helix_angle_deg']:g})")
        return None
    gear = Gear(
        v["normal_module_mm"],
        v["teeth"],
        v["helix_angle_deg"],
        Hand(v["hand"] or "right"),  # a spur gear has no hand: right by convention, never used
        v["normal_pressure_angle_deg"],
        v["face_width_mm"],
        v["profile_shift"],
        v["tip_diameter_mm"],
        v["root_diameter_mm"],
    )
    if gear.root_radius_mm <= 0 or gear.root_radius_mm >= gear.tip_radius_mm:
        c.add("gear.root_diameter_mm", "root diameter must be in (0, tip diameter)")
        return None
    _drawing_target(c, v, gear)
    return gear


#: the two forms of a drawing's target: (target key, its deviations, the keys it needs, it alone takes)
TARGET_FORMS = (
    ("span_target_mm", ("span_upper_mm", "span_lower_mm"), (), ("span_teeth",)),
    ("over_balls_target_mm", ("over_balls_upper_mm", "over_balls_lower_mm"), ("ball_diameter_mm",), ()),
)


def _drawing_target(c: Collector, v: dict[str, Any], gear: Gear) -> DrawingTarget | None:
    """The drawing's span or over-balls target of a ``[gear]`` (docs/shop.md "Drawing
    targets"); a mixture of the two forms, a lone deviation or a target further than
    MAX_TARGET_DX_MODULES x m_n (as infeed) from the zero-backlash nominal is refused."""
    given = [form for form in TARGET_FORMS if v.get(form[0]) is not None]
    n = len(c)
    if len(given) == 2:
        c.add("gear.over_balls_target_mm", "give span_target_mm or over_balls_target_mm, not both")
    for key, devs, needs, own in TARGET_FORMS:
        present = [k for k in (*devs, *needs, *own) if v.get(k) is not None]
        if v.get(key) is None:
            for k in present:
                c.add(f"gear.{k}", f"belongs to gear.{key}, which is not given")
            continue
        if sum(v.get(k) is not None for k in devs) == 1:
            c.add(f"gear.{devs[0]}", f"give both gear.{devs[0]} and gear.{devs[1]}, or neither")
        elif devs[0] in present and v[devs[0]] < v[devs[1]]:
            up, low = v[devs[0]], v[devs[1]]
            c.add(f"gear.{devs[0]}", f"upper deviation {up:g} mm is below the lower {low:g} mm")
        for k in needs:
            if v.get(k) is None:
                c.add(f"gear.{k}", f"required with gear.{key}")
    if len(c) > n or not given:
        return None
    key, devs, _, _ = given[0]
    # k only with a span target (a gear without one needs no span, which some cannot have)
    k_span = (v.get("span_teeth") or gear.span_teeth()) if key == "span_target_mm" else 0
    if key == "span_target_mm" and k_span >= gear.teeth:
        c.add("gear.span_teeth", f"k = {k_span} must be below the tooth count {gear.teeth}")
        return None
    target = DrawingTarget(
        "span" if key == "span_target_mm" else "over_balls",
        v[key],
        v.get(devs[0]) or 0.0,
        v.get(devs[1]) or 0.0,
        k_span,
        v.get("ball_diameter_mm") or 0.0,
    )
    try:
        dx = target.offset_mm(gear)
    except KinematicsError as exc:
        c.add(f"gear.{key}", str(exc))
        return None
    limit = MAX_TARGET_DX_MODULES * gear.normal_module_mm
    if not abs(dx) <= limit:
        c.add(
            f"gear.{key}",
            f"aim {target.aim_mm:.4f} mm vs the zero-backlash {target.zero_backlash_mm(gear):.4f} mm asks "
            f"dX {dx:+.4f} mm of the last cut: more than {MAX_TARGET_DX_MODULES:g} m_n = {limit:.4f} mm",
        )
        return None
    return target


def load_gear_target(path: Path) -> DrawingTarget | None:
    """The drawing's target of a gear profile (None without one).  Its problems are
    reported by :func:`gear_from` through the job's loader; here they are dropped."""
    lo = Loader()
    doc = lo.read(path, "gears", "gear")
    if doc is None or not isinstance(doc.get("gear"), dict):
        return None
    c = lo.collector(display(path))
    v = c.validate("gear", doc["gear"], GEAR_KEYS)
    gear = gear_from(display(path), doc, Loader())
    return None if gear is None or len(c) else _drawing_target(c, v, gear)


def hob_from(disp: str, doc: dict[str, Any], lo: Loader) -> Hob | None:
    """A :class:`Hob` from a document with a ``[hob]`` table (problems go to ``lo``)."""
    c = lo.collector(disp)
    c.tables(doc, {"hob"}, {"hob"})
    n = len(c)
    v = c.validate("hob", doc.get("hob", {}), HOB_KEYS)
    if len(c) > n or "hob" not in doc:
        return None
    if all(v[k] is None for k in HOB_SIZE_KEYS):
        c.add("hob.pitch_diameter_mm", "give hob.pitch_diameter_mm or hob.lead_angle_deg (a data sheet's)")
        return None
    d0 = v["pitch_diameter_mm"]
    if d0 is None:  # from the lead angle of the data sheet: sin(gamma) = z0 m_n / d0
        d0 = v["starts"] * v["normal_module_mm"] / math.sin(math.radians(v["lead_angle_deg"]))
    if v["outside_diameter_mm"] <= d0:
        what = (
            "hob.pitch_diameter_mm"
            if v["pitch_diameter_mm"] is not None
            else f"d0 = {d0:.4f} mm (from hob.lead_angle_deg)"
        )
        c.add("hob.outside_diameter_mm", f"must be larger than {what}")
    s = v["starts"] * v["normal_module_mm"] / d0
    if not 0 < s < 1:
        c.add("hob.pitch_diameter_mm", f"starts x module / pitch diameter = {s:.4g}: no real lead angle")
        return None
    hob = Hob(
        v["starts"],
        v["normal_module_mm"],
        v["normal_pressure_angle_deg"],
        d0,
        v["outside_diameter_mm"],
        Hand(v["hand"]),
        v["length_mm"],
    )
    if v["lead_angle_deg"] is not None and v["pitch_diameter_mm"] is not None:
        derived = math.degrees(hob.lead_angle_rad)
        if abs(derived - v["lead_angle_deg"]) > LEAD_ANGLE_TOL_DEG:
            c.add(
                "hob.lead_angle_deg",
                f"{v['lead_angle_deg']:g} deg disagrees with asin(starts x module / pitch diameter) = "
                f"{derived:.4f} deg (tolerance 1 arcmin)",
            )
    return hob


# -- drive profiles ------------------------------------------------------------------------
def load_drive_profile(path: Path | str, lo: Loader | None = None) -> Any:
    """Validate a drive profile with the loader of the driver its ``protocol`` key names
    (``DriverFactory.load_profile`` of that entry point).  Returns the validated profile,
    or None after problems (which go to ``lo``, or are raised without one)."""
    path = Path(path)
    own = lo is None
    lo = lo or Loader()
    key = path.resolve()
    if key in lo.checked_drives:
        return lo.checked_drives[key]
    disp = display(path)
    c = lo.collector(disp)
    result = None
    try:
        raw = read_toml(path, disp)
    except ProfileError as exc:
        lo.problems.extend(exc.problems)
        raw = None
    if raw is not None:
        proto = raw.get("protocol")
        installed = ", ".join(sorted(registry.available())) or "none"
        if proto is None:
            c.add(
                "protocol", f"missing required key: the driver of this drive profile (installed: {installed})"
            )
        elif not isinstance(proto, str) or proto not in registry.available():
            c.add("protocol", f"must name an installed driver ({installed}), got {proto!r}")
        else:
            try:
                result = registry.load(proto).load_profile(str(path))
            except ProfileError as exc:
                lo.problems.extend(exc.problems)
            except DriverLoadError as exc:
                c.add("protocol", str(exc))
    lo.checked_drives[key] = result
    if own and lo.problems:
        raise ProfileError(lo.problems)
    return result


# -- machine -------------------------------------------------------------------------------
def _buses(c: Collector, doc: dict[str, Any]) -> dict[str, BusConfig]:
    buses: dict[str, BusConfig] = {}
    raw = doc.get("buses", {})
    if not isinstance(raw, dict) or not raw:
        c.add("buses", "needs at least one [buses.NAME] table")
        return buses
    for name, t in raw.items():
        b = c.validate(f"buses.{name}", t, BUS_KEYS)
        if len(b) == len(BUS_KEYS):
            buses[name] = BusConfig(name, b["driver"], b["spec"], b["bitrate_bps"], b["simulate"])
    return buses


def _axis(
    c: Collector, lo: Loader, path: Path, letter: str, raw: Any, buses: dict[str, Any]
) -> AxisConfig | None:
    where = f"axes.{letter}"
    k0 = len(c)
    a = c.validate(where, raw, AXIS_KEYS)
    want_kind = "rotary" if letter in ROTARY_AXES else "linear"
    if a.get("kind") not in (None, want_kind):
        c.add(f"{where}.kind", f"axis {letter} must be {want_kind}")
    if isinstance(raw, dict):
        has_lead = raw.get("lead_mm") is not None
        if want_kind == "linear" and not has_lead:
            c.add(f"{where}.lead_mm", "missing: required for a linear axis")
        if want_kind == "rotary" and has_lead:
            c.add(f"{where}.lead_mm", "only linear axes have a lead")
    if "bus" in a and a["bus"] not in buses:
        c.add(f"{where}.bus", f"undefined reference {a['bus']!r}: no [buses.{a['bus']}]")
    lo_pos, hi_pos = a.get("min_position"), a.get("max_position")
    if lo_pos is not None and hi_pos is not None and lo_pos >= hi_pos:
        c.add(f"{where}.min_position", "must be below max_position")
    drive = lo.resolve(a["drive"], "drives", path, (c.file, f"{where}.drive")) if "drive" in a else None
    if drive is not None:
        load_drive_profile(drive, lo)
    if drive is None or len(c) > k0:
        return None
    return AxisConfig(
        letter,
        a["bus"],
        a["address"],
        str(drive),
        a["kind"],
        a["counts_per_rev"],
        (a["reduction"][0], a["reduction"][1]),
        Fraction(str(a["lead_mm"])) if a["lead_mm"] is not None else None,
        a["direction"],
        a["max_speed"],
        a["max_accel"],
        a["min_position"],
        a["max_position"],
        a["sim_model"] or DEFAULT_SIM_MODEL.get(letter, "linear"),
    )


def machine_from(path: Path, disp: str, doc: dict[str, Any], lo: Loader) -> Machine | None:
    """A :class:`Machine` from a machine document (problems go to ``lo``)."""
    from .rules import machine_problems

    c = lo.collector(disp)
    c.tables(doc, {"machine", "buses", "axes", "monitor", "overrides", "probe"}, {"machine", "buses", "axes"})
    n = len(c)
    m = c.validate("machine", doc.get("machine", {}), MACHINE_KEYS)
    buses = _buses(c, doc)
    raw_axes = doc.get("axes", {})
    if not isinstance(raw_axes, dict):
        c.add("axes", f"must be a table of [axes.L] tables, got {type(raw_axes).__name__}")
        raw_axes = {}
    for letter in raw_axes:
        if letter not in AXIS_LETTERS:
            c.add(f"axes.{letter}", f"unknown axis (known: {', '.join(AXIS_LETTERS)})")
    for letter in REQUIRED_AXES:
        if letter not in raw_axes:
            c.add(f"axes.{letter}", "missing required axis")
    raw_buses = doc.get("buses", {}) if isinstance(doc.get("buses"), dict) else {}
    axes: dict[str, AxisConfig] = {}
    for letter in AXIS_LETTERS:
        if letter in raw_axes:
            axis = _axis(c, lo, path, letter, raw_axes[letter], raw_buses)
            if axis is not None:
                axes[letter] = axis
    k1 = len(c)
    mon = c.validate("monitor", doc.get("monitor", {}), MONITOR_KEYS)
    if len(c) == k1 and not (mon["sync_fine_um"] < mon["sync_coarse_um"] < mon["sync_retract_um"]):
        c.add("monitor.sync_coarse_um", "windows must grow: sync_fine_um < sync_coarse_um < sync_retract_um")
    ov = c.validate("overrides", doc.get("overrides", {}), OVERRIDE_KEYS)
    probe = _probe(c, lo, doc, axes)
    if len(c) > n:
        return None
    machine = Machine(
        disp, m["name"], m["description"], m["cycle_ms"] / 1000.0, m["coupling"], buses, axes, mon, ov, probe
    )
    for p in machine_problems(machine, lo.checked_drives):
        lo.problems.append(p)
    return None if len(c) > n else machine


def _probe(
    c: Collector, lo: Loader, doc: dict[str, Any], axes: dict[str, AxisConfig]
) -> dict[str, Any] | None:
    """The ``[probe]`` table (None when absent): its axis must be one of the machine's, and
    that axis's drive profile must map the digital inputs every SYNC (CiA 402: 0x60FD in a
    TPDO with transmission = 1)."""
    k = len(c)
    probe = c.validate("probe", doc["probe"], PROBE_KEYS) if "probe" in doc else None
    if probe is None or len(c) > k:
        return None
    letter = probe["axis"]
    cfg = axes.get(letter)
    if cfg is None:
        c.add("probe.axis", f"the machine has no axis {letter} ([axes.{letter}])")
        return None
    prof = lo.checked_drives.get(Path(cfg.drive).resolve())
    if prof is not None and not getattr(prof, "maps_digital_inputs", False):
        c.add(
            "probe.axis",
            f"the drive profile of axis {letter} ({display(Path(cfg.drive))}) maps no digital_inputs "
            "(0x60FD) in a [[tpdo]] with transmission = 1 (its tpdo.objects): the probe input cannot "
            "be read; use a profile that does (hobsync-cia402-probe)",
        )
    return probe


def load_gear(path: Path | str, lo: Loader | None = None) -> Gear:
    return _load_one(Path(path), "gears", "gear", gear_from, lo)


def load_hob(path: Path | str, lo: Loader | None = None) -> Hob:
    return _load_one(Path(path), "hobs", "hob", hob_from, lo)


def load_machine(path: Path | str, lo: Loader | None = None) -> Machine:
    p = Path(path)
    return _load_one(p, "machines", "machine", lambda d, doc, lo_: machine_from(p, d, doc, lo_), lo)


def _load_one(path: Path, kind: str, table: str, build: Any, lo: Loader | None) -> Any:
    own = lo is None
    lo = lo or Loader()
    doc = lo.read(path, kind, table)
    obj = build(display(path), doc, lo) if doc is not None else None
    if own and lo.problems:
        raise ProfileError(lo.problems)
    return obj


def resolve_path(ref: str, kind: str) -> Path:
    """A user-given reference (a path, or a built-in name) to a file; ProfileError if none."""
    p = Path(ref)
    if p.is_file():
        return p
    lo = Loader()
    found = lo.resolve(ref, kind, None, (ref, "(argument)"))
    if found is None:
        raise ProfileError(lo.problems)
    return found


# -- job -------------------------------------------------------------------------------------
def _cuts(
    c: Collector, doc: dict[str, Any], method: Method, feed: FeedDirection, hob: Hob | None
) -> list[Cut]:
    """The ``[[cuts]]``; a cutting speed becomes the hob speed at the hob's outside
    diameter, n = 1000 v_c / (pi d_a0) (without a valid hob: its problem is said)."""
    cuts: list[Cut] = []
    raw = doc.get("cuts", [])
    if not isinstance(raw, list) or not raw:
        c.add("cuts", "needs at least one [[cuts]] table")
        return cuts
    for i, t in enumerate(raw):
        v = c.validate(f"cuts[{i}]", t, CUT_KEYS)
        given = [k for k in CUT_SPEED_KEYS if isinstance(t, dict) and k in t]
        if len(given) != 1:
            got = "both" if given else "neither"
            c.add(f"cuts[{i}]", f"give exactly one of {' and '.join(CUT_SPEED_KEYS)}, got {got}")
            continue
        if len(v) != len(CUT_KEYS) or v[given[0]] is None or hob is None:
            continue
        v_c = v["cutting_speed_m_per_min"]
        rpm = v["hob_speed_rpm"] if v_c is None else 1000.0 * v_c / (math.pi * hob.outside_diameter_mm)
        cuts.append(
            Cut(
                v["name"] or f"cut {i + 1}",
                v["depth_mm"],
                v["feed_mm_per_rev"],
                rpm,
                Method(v["method"]) if v["method"] else method,
                FeedDirection(v["feed_direction"]) if v["feed_direction"] else feed,
                v_c,
            )
        )
    return cuts


def _extras(c: Collector, doc: dict[str, Any]) -> dict[str, float]:
    extras: dict[str, float] = {}
    for table, keys, name in (
        ("crowning", CROWNING_KEYS, "amount_um"),
        ("taper", TAPER_KEYS, "angle_deg"),
        ("diagonal", DIAGONAL_KEYS, "shift_per_feed"),
    ):
        if table in doc:
            v = c.validate(table, doc[table], keys)
            if name in v:
                extras[table] = v[name]
    return extras


def _mesh_problems(c: Collector, gear: Gear, hob: Hob, cuts: list[Cut]) -> None:
    try:
        hobbing_relation(gear, hob)
    except KinematicsError as exc:
        c.add("job.hob", str(exc))
    depth_total = gear.tip_radius_mm - gear.root_radius_mm
    for i, cut in enumerate(cuts):
        if cut.depth_mm > depth_total * 1.5:
            c.add(
                f"cuts[{i}].depth_mm",
                f"{cut.depth_mm:g} mm is deeper than 1.5 x the tooth depth {depth_total:.3f} mm",
            )
    for i in range(1, len(cuts)):
        if cuts[i].depth_mm < cuts[i - 1].depth_mm:
            c.add(f"cuts[{i}].depth_mm", "cuts must not get shallower")


def load_job(path: Path | str, *, machine_rules: bool = True) -> Job:
    """Load a job with its gear, hob and machine; validate all, then the mesh, then (with
    ``machine_rules``) everything the job asks of the machine (speeds, feeds, travel)."""
    from .rules import job_problems

    path = Path(path)
    lo = Loader()
    disp = display(path)
    doc = lo.read(path, "jobs", "job")
    if doc is None:
        raise ProfileError(lo.problems)
    c = lo.collector(disp)
    c.tables(doc, {"job", "cuts", "crowning", "taper", "diagonal", "shift"}, {"job", "cuts"})
    j = c.validate("job", doc.get("job", {}), JOB_KEYS)
    refs: dict[str, Any] = {}
    for key, kind, loader in (
        ("gear", "gears", load_gear),
        ("hob", "hobs", load_hob),
        ("machine", "machines", load_machine),
    ):
        if j.get(key) is None:
            continue
        p = lo.resolve(j[key], kind, path, (disp, f"job.{key}"))
        if p is not None:
            refs[key] = (p, loader(p, lo))
    method = Method(j.get("method") or "climb")
    feed = FeedDirection(j.get("feed_direction") or "down")
    gear = refs.get("gear", (None, None))[1]
    hob = refs.get("hob", (None, None))[1]
    cuts = _cuts(c, doc, method, feed, hob)
    extras = _extras(c, doc)
    machine = refs.get("machine", (None, None))[1]
    if gear is not None and hob is not None:
        _mesh_problems(c, gear, hob, cuts)
    if lo.problems or gear is None or hob is None or machine is None:
        raise ProfileError(lo.problems or [Problem(disp, "job", "incomplete")])
    job = Job(
        disp,
        j["name"],
        gear,
        hob,
        machine,
        display(refs["gear"][0]),
        display(refs["hob"][0]),
        method,
        feed,
        j["clearance_mm"] if j["clearance_mm"] is not None else 2.25 * gear.normal_module_mm,
        j["blank_diameter_mm"] if j["blank_diameter_mm"] is not None else 2 * gear.tip_radius_mm,
        j["hob_shift_mm"],
        j["shift_between_parts_mm"],
        j["parts"],
        j["phase_deg"],
        tuple(cuts),
        extras.get("crowning", 0.0),
        extras.get("taper", 0.0),
        extras.get("diagonal", 0.0),
        {"drawing_target": target} if (target := load_gear_target(refs["gear"][0])) is not None else {},
    )
    job = _with_hob_management(c, doc, job, refs["hob"][0])
    if lo.problems:
        raise ProfileError(lo.problems)
    if machine_rules:
        problems = job_problems(job)
        if problems:
            raise ProfileError(problems)
    return job


# -- hob management (docs/shop.md, "Hob management") --------------------------------------
def hob_life(path: Path | str) -> dict[str, Any]:
    """A hob profile's life limits: ``{"life_parts": int | None, "life_m": float | None}``
    (its ``[hob]`` table through ``extends``; ProfileError after problems)."""
    path = Path(path)
    lo = Loader()
    doc = lo.read(path, "hobs", "hob")
    load_hob(path)  # every problem of the hob profile first
    if doc is None:
        raise ProfileError(lo.problems)
    v = lo.collector(display(path)).validate("hob", doc.get("hob", {}), HOB_KEYS)
    return {"life_parts": v["life_parts"], "life_m": v["life_m"]}


def _shift_table(c: Collector, doc: dict[str, Any], job: Job) -> ShiftStrategy | None:
    """The job's ``[shift]`` table, checked against the job: the keys its strategy needs,
    a Y axis, no second way of shifting, a step inside the usable hob length."""
    if "shift" not in doc:
        return None
    n = len(c)
    v = c.validate("shift", doc["shift"], SHIFT_KEYS)
    if len(c) > n:
        return None
    strategy = v["strategy"]
    needs = {
        "per_part": ("step_mm",),
        "every_n_parts": ("step_mm", "every_parts"),
        "continuous": ("step_mm",),
    }
    for key in needs.get(strategy, ()):
        if v[key] is None:
            c.add(f"shift.{key}", f"required by shift.strategy = {strategy!r}")
    for key in ("step_mm", "every_parts"):
        if v[key] is not None and key not in needs.get(strategy, ()):
            c.add(f"shift.{key}", f"not used by shift.strategy = {strategy!r}")
    if strategy == "diagonal" and not job.diagonal_shift_per_feed:
        c.add("shift.strategy", "'diagonal' needs a [diagonal] table with shift_per_feed")
    if job.shift_between_parts_mm:
        c.add("job.shift_between_parts_mm", "give the shift between parts here or as [shift], not both")
    if "Y" not in job.machine.axes:
        c.add("shift.strategy", f"a shift strategy needs a Y (shift) axis, which {job.machine.file} has not")
    if len(c) > n:
        return None
    s = ShiftStrategy(strategy, v["step_mm"] or 0.0, v["every_parts"] or 1, v["at_end"])
    plan = JobPlan.of(_replace_extra(job, {"shift": s}))
    lo_y, hi_y = plan.shift_window_mm()
    usable = hi_y - lo_y
    walk = max(abs(s.step_mm), abs(plan.part_walk_mm()))
    if usable <= 0 or walk > usable:
        key = "shift.step_mm" if strategy != "diagonal" else "diagonal.shift_per_feed"
        c.add(
            key,
            f"a step of {walk:.3f} mm does not fit the hob's usable length {usable:.3f} mm "
            f"(hob length {job.hob.length_mm:g} mm less the working zone at the deepest cut)",
        )
        return None
    y_axis = job.machine.axes["Y"]
    for end, limit, beyond in ((lo_y, y_axis.min_position, "below"), (hi_y, y_axis.max_position, "above")):
        if limit is not None and (end < limit if beyond == "below" else end > limit):
            c.add(
                "shift.strategy",
                f"the usable hob length reaches Y = {end:.3f} mm, {beyond} axes.Y's soft limit {limit:g} mm "
                f"of {job.machine.file}: the strategy walks the whole usable length",
            )
            return None
    return s


def _replace_extra(job: Job, extra: dict[str, Any]) -> Job:
    import dataclasses

    return dataclasses.replace(job, extra={**job.extra, **extra})


def _with_hob_management(c: Collector, doc: dict[str, Any], job: Job, hob_path: Path) -> Job:
    """The job with its ``[shift]`` strategy and its hob's life limits in ``job.extra``
    (``"shift"``: :class:`ShiftStrategy`; ``"hob_life"``: :func:`hob_life`)."""
    shift = _shift_table(c, doc, job)
    extra: dict[str, Any] = {"hob_life": hob_life(hob_path)}
    if shift is not None:
        extra["shift"] = shift
    return _replace_extra(job, extra)


def check_file(path: Path | str) -> str:
    """Validate any profile; the kind is taken from its top table.  Returns the kind."""
    path = Path(path)
    doc = read_toml(path, display(path))
    for table, loader in (
        ("job", load_job),
        ("gear", load_gear),
        ("hob", load_hob),
        ("machine", load_machine),
    ):
        if table in doc:
            loader(path)
            return table
    if "protocol" in doc:
        load_drive_profile(path)
        return f"drive, {doc['protocol']}"
    raise ProfileError(
        [
            Problem(
                display(path),
                "(file)",
                "not a hobsync profile: needs a [gear], [hob], [machine] or [job] table, "
                "or a drive profile's protocol key",
            )
        ]
    )


__all__ = [
    "AxisConfig",
    "BusConfig",
    "Cut",
    "Job",
    "Loader",
    "Machine",
    "builtin_dir",
    "builtin_profiles",
    "check_file",
    "gear_from",
    "hob_from",
    "hob_life",
    "load_drive_profile",
    "load_gear",
    "load_gear_target",
    "load_hob",
    "load_job",
    "load_machine",
    "resolve_path",
]
