"""The declared keys of every gear, hob, machine and job profile: one source of truth for
the validation (:class:`~hobsync.controller.config.collector.Collector`), the key tables of
the profile READMEs (:mod:`hobsync.controller.config.describe`) and the docs.

Each :class:`Key` carries its type, whether it is required or its default, its rule (a
named :class:`~hobsync.controller.config.collector.Rule` with its bounds), its unit and a
line of documentation.

Every number has physical bounds: generous (any real hobbing job fits inside them), they
keep the arithmetic finite and refuse nonsense before anything is computed.  Rules that
need more than one key (the blank against the gear, the hob shift against the hob's
length, the travel of every axis, encoder resolution) are in
:mod:`hobsync.controller.config.rules`.
"""

from __future__ import annotations

from .collector import Key, Range, Values

HANDS = ("right", "left")

MAX_TEETH = 5000
MAX_STARTS = 12
MAX_PROFILE_SHIFT = 3.0  #: modules
MAX_COUNTS_PER_REV = 1 << 32  #: a 32-bit encoder (the drives' velocities are INT32)
MAX_PARTS = 100_000
MODULE = Range(0.05, 100)  #: mm
LENGTH = Range(0, 5000, lo_open=True)  #: mm (a face width)
DIAMETER = Range(0, 20_000, lo_open=True)  #: mm (gears, blanks)
HOB_SIZE = Range(0, 1000, lo_open=True)  #: mm (hob diameters and length)
POSITION = Range(-1e6, 1e6)  #: deg or mm (soft limits)
SHIFT = Range(-5000, 5000)  #: mm (a hob shift)
WINDOW = Range(0, 10_000, lo_open=True)  #: µm (sync windows)
PRESSURE_ANGLE = Range(0, 45, lo_open=True, hi_open=True)  #: deg
DEVIATION = Range(-10, 10)  #: mm (a drawing's upper or lower deviation)


def _extends() -> Key:
    return Key("str", required=False, doc="a profile of the same kind to start from")


GEAR_KEYS: dict[str, Key] = {
    "extends": _extends(),
    "name": Key("str", required=False, default="", doc="free text"),
    "normal_module_mm": Key("float", rule=MODULE, unit="mm", doc="normal module m_n"),
    "teeth": Key("int", rule=Range(1, MAX_TEETH), doc="number of teeth z"),
    "helix_angle_deg": Key(
        "float",
        rule=Range(-90, 90, lo_open=True, hi_open=True),
        unit="deg",
        doc="helix angle at the reference circle; 0 = spur",
    ),
    "hand": Key(
        "str", required=False, choices=HANDS, doc='"right" or "left"; needed for a helical gear, not for spur'
    ),
    "normal_pressure_angle_deg": Key("float", rule=PRESSURE_ANGLE, unit="deg", doc="alpha_n"),
    "face_width_mm": Key("float", rule=LENGTH, unit="mm", doc="face width b"),
    "profile_shift": Key(
        "float",
        required=False,
        default=0.0,
        rule=Range(-MAX_PROFILE_SHIFT, MAX_PROFILE_SHIFT),
        unit="modules",
        doc="profile shift coefficient x",
    ),
    "tip_diameter_mm": Key(
        "float", required=False, rule=DIAMETER, unit="mm", doc="default d + 2 m_n (1 + x)"
    ),
    "root_diameter_mm": Key(
        "float", required=False, rule=DIAMETER, unit="mm", doc="default d - 2 m_n (1.25 - x)"
    ),
    # the drawing's target (docs/shop.md "Drawing targets"): a span W_k or a dimension over
    # two balls M_dK, each with an optional upper and lower deviation (both or neither)
    "span_target_mm": Key(
        "float", required=False, rule=DIAMETER, unit="mm", doc="drawing's span W_k (or over_balls_target_mm)"
    ),
    "span_teeth": Key(
        "int", required=False, rule=Range(2, MAX_TEETH), doc="k of the drawing's span, default the sheet's k"
    ),
    "span_upper_mm": Key("float", required=False, rule=DEVIATION, unit="mm", doc="upper deviation of W_k"),
    "span_lower_mm": Key("float", required=False, rule=DEVIATION, unit="mm", doc="lower deviation of W_k"),
    "over_balls_target_mm": Key(
        "float", required=False, rule=DIAMETER, unit="mm", doc="drawing's M_dK (with ball_diameter_mm)"
    ),
    "ball_diameter_mm": Key("float", required=False, rule=Range(0, 500, lo_open=True), unit="mm", doc="D_M"),
    "over_balls_upper_mm": Key("float", required=False, rule=DEVIATION, unit="mm", doc="upper dev. of M_dK"),
    "over_balls_lower_mm": Key("float", required=False, rule=DEVIATION, unit="mm", doc="lower dev. of M_dK"),
}

HOB_KEYS: dict[str, Key] = {
    "extends": _extends(),
    "name": Key("str", required=False, default=""),
    "starts": Key("int", rule=Range(1, MAX_STARTS, note="(starts = 0 is no hob)"), doc="threads z0"),
    "normal_module_mm": Key("float", rule=MODULE, unit="mm"),
    "normal_pressure_angle_deg": Key("float", rule=PRESSURE_ANGLE, unit="deg"),
    "pitch_diameter_mm": Key(
        "float", required=False, rule=HOB_SIZE, unit="mm", doc="reference diameter d0 (or lead_angle_deg)"
    ),
    "outside_diameter_mm": Key("float", rule=HOB_SIZE, unit="mm", doc="tip diameter d_a0"),
    "hand": Key("str", choices=HANDS),
    "length_mm": Key("float", rule=HOB_SIZE, unit="mm", doc="usable length along the hob axis"),
    "lead_angle_deg": Key(
        "float",
        required=False,
        rule=Range(0, 45, lo_open=True),
        unit="deg",
        doc="lead angle at d0, as data sheets give it: d0 = starts x module / sin(angle) when "
        "pitch_diameter_mm is not given, else checked against it",
    ),
    "life_parts": Key(
        "int",
        required=False,
        rule=Range(1, 10_000_000),
        doc="hob life: parts between sharpenings (hob management, docs/shop.md)",
    ),
    "life_m": Key(
        "float",
        required=False,
        rule=Range(0, 1e9, lo_open=True),
        unit="m",
        doc="hob life: cutting path between sharpenings, pi d_a0 x hob revolutions in the passes",
    ),
}
#: a hob gives at least one of these (data sheets give the lead angle, drawings d0)
HOB_SIZE_KEYS = ("pitch_diameter_mm", "lead_angle_deg")
#: a helical gear (helix_angle_deg other than 0) needs these; a spur gear does not
HELICAL_KEYS = ("hand",)

MACHINE_KEYS: dict[str, Key] = {
    "extends": _extends(),
    "name": Key("str"),
    "description": Key("str", required=False, default=""),
    "cycle_ms": Key(
        "float", required=False, default=2.0, rule=Range(0.25, 100), unit="ms", doc="engine period"
    ),
    "coupling": Key("str", required=False, default="setpoint", choices=("setpoint", "actual")),
}

BUS_KEYS: dict[str, Key] = {
    "driver": Key("str", doc="driver name in the hobsync.drivers entry-point group (cia402, modbus)"),
    "spec": Key(
        "str", doc="python-can spec (virtual:NAME, socketcan:can0, udp_multicast:GROUP) or tcp:/rtu:"
    ),
    "bitrate_bps": Key(
        "int",
        required=False,
        default=1_000_000,
        rule=Range(10_000, 1_000_000),
        unit="bit/s",
        doc="classic CAN",
    ),
    "simulate": Key("bool", required=False, default=False, doc="start embedded drive simulators on this bus"),
}

AXIS_KEYS: dict[str, Key] = {
    "bus": Key("str", doc="name of a [buses.NAME] table"),
    "address": Key("int", rule=Range(1, 247), doc="CANopen node id (1-127) or Modbus device id (1-247)"),
    "drive": Key("str", doc="drive profile: built-in name or relative path (profiles/drives/)"),
    "kind": Key("str", choices=("rotary", "linear")),
    "counts_per_rev": Key(
        "int", rule=Range(4, MAX_COUNTS_PER_REV), unit="counts", doc="encoder counts per motor revolution"
    ),
    "reduction": Key("int_pair", required=False, default=[1, 1], doc="[motor revs, axis revs] (exact)"),
    "lead_mm": Key(
        "float",
        required=False,
        rule=Range(0, 1000, lo_open=True),
        unit="mm",
        doc="linear axes: axis mm per axis-side screw rev",
    ),
    "direction": Key("int", required=False, default=1, rule=Values((1, -1))),
    "max_speed": Key(
        "float",
        rule=Range(0, 100_000, lo_open=True),
        unit="rpm or mm/min",
        doc="rpm (rotary) or mm/min (linear)",
    ),
    "max_accel": Key(
        "float",
        rule=Range(0, 100_000, lo_open=True),
        unit="rev/s^2 or mm/s^2",
        doc="rev/s^2 (rotary) or mm/s^2 (linear)",
    ),
    "min_position": Key("float", required=False, rule=POSITION, unit="deg or mm", doc="soft limit"),
    "max_position": Key("float", required=False, rule=POSITION, unit="deg or mm", doc="soft limit"),
    "sim_model": Key(
        "str", required=False, choices=("hob_spindle", "table", "linear"), doc="simulator preset"
    ),
}

MONITOR_KEYS: dict[str, Key] = {
    "sync_fine_um": Key(
        "float", required=False, default=2.0, rule=WINDOW, unit="µm", doc="in-sync window at the pitch circle"
    ),
    "sync_coarse_um": Key(
        "float", required=False, default=10.0, rule=WINDOW, unit="µm", doc="window held during a stop"
    ),
    "sync_retract_um": Key(
        "float", required=False, default=30.0, rule=WINDOW, unit="µm", doc="beyond this: stop and retract"
    ),
    "max_data_age_cycles": Key("int", required=False, default=3, rule=Range(1, 1000), unit="cycles"),
    "max_overruns": Key(
        "int", required=False, default=5, rule=Range(1, 1000), doc="consecutive late cycles before a stop"
    ),
    "following_error_mm": Key(
        "float",
        required=False,
        default=0.2,
        rule=Range(0.001, 10),
        unit="mm or deg",
        doc="following-error limit of X, Y, Z and A (B and C: against the sync windows)",
    ),
}

#: the tooth-gap probe of a machine that re-cuts pre-cut gears: an inductive switch on a
#: manufacturer digital input of one axis's drive (CiA 402 0x60FD bits 16..31; bit set =
#: tooth); the table absent: no probe (docs/shop.md, "Tooth-gap probe")
PROBE_KEYS: dict[str, Key] = {
    "axis": Key(
        "str",
        required=False,
        default="C",
        choices=("B", "C", "X", "Y", "Z", "A"),
        doc="the axis whose drive has the probe input (its drive profile maps digital_inputs)",
    ),
    "input_bit": Key(
        "int", required=False, default=16, rule=Range(16, 31), doc="0x60FD bit of the probe (manufacturer)"
    ),
    "offset_deg": Key(
        "float",
        required=False,
        default=0.0,
        rule=Range(-360, 360),
        unit="deg",
        doc="table angle from the probe to the hob's cutting point (phase = C_gap + offset)",
    ),
    "speed_deg_per_s": Key(
        "float",
        required=False,
        default=12.0,
        rule=Range(0, 360, lo_open=True),
        unit="deg/s",
        doc="table speed of the measuring move (edge error <= speed x cycle / 2)",
    ),
    "gaps": Key(
        "int", required=False, default=2, rule=Range(1, 1000), doc="whole gaps measured and averaged"
    ),
}

#: the operator's overrides (a share of the programmed value); the hob speed stays within the
#: hob's and the B axis's limits whatever the override
OVERRIDE_KEYS: dict[str, Key] = {
    "feed_min": Key("float", required=False, default=0.0, rule=Range(0, 1), doc="lowest feed override"),
    "feed_max": Key(
        "float", required=False, default=1.5, rule=Range(1, 2), doc="highest feed override (Z and X feed)"
    ),
    "hob_min": Key("float", required=False, default=0.5, rule=Range(0.1, 1), doc="lowest hob override"),
    "hob_max": Key("float", required=False, default=1.2, rule=Range(1, 1.5), doc="highest hob override"),
}

JOB_KEYS: dict[str, Key] = {
    "extends": _extends(),
    "name": Key("str", required=False, default=""),
    "gear": Key("str", doc="gear profile"),
    "hob": Key("str", doc="hob profile"),
    "machine": Key("str", doc="machine profile"),
    "method": Key("str", required=False, default="climb", choices=("climb", "conventional")),
    "feed_direction": Key("str", required=False, default="down", choices=("down", "up")),
    "clearance_mm": Key(
        "float",
        required=False,
        rule=Range(0, 100, lo_open=True),
        unit="mm",
        doc="radial retract clearance, default 2.25 m_n",
    ),
    "blank_diameter_mm": Key(
        "float", required=False, rule=DIAMETER, unit="mm", doc="default: the gear's tip diameter"
    ),
    "hob_shift_mm": Key(
        "float", required=False, default=0.0, rule=SHIFT, unit="mm", doc="hob shift Y for the first part"
    ),
    "shift_between_parts_mm": Key("float", required=False, default=0.0, rule=SHIFT, unit="mm"),
    "parts": Key("int", required=False, default=1, rule=Range(1, MAX_PARTS)),
    "phase_deg": Key(
        "float",
        required=False,
        rule=Range(-360, 360),
        unit="deg",
        doc="stored tooth-gap phase of a pre-cut gear (C at a gap)",
    ),
}

CUT_KEYS: dict[str, Key] = {
    "name": Key("str", required=False, default=""),
    "depth_mm": Key(
        "float", rule=Range(0, 100, lo_open=True), unit="mm", doc="radial depth below the blank's tip"
    ),
    "feed_mm_per_rev": Key(
        "float", rule=Range(0.001, 100), unit="mm/rev", doc="axial feed per work revolution"
    ),
    "hob_speed_rpm": Key(
        "float", required=False, rule=Range(0.1, 20_000), unit="rpm", doc="or cutting_speed_m_per_min"
    ),
    "cutting_speed_m_per_min": Key(
        "float",
        required=False,
        rule=Range(1, 2000),
        unit="m/min",
        doc="cutting speed at the hob's outside diameter, v_c = pi d_a0 n / 1000 (or hob_speed_rpm)",
    ),
    "method": Key("str", required=False, choices=("climb", "conventional")),
    "feed_direction": Key("str", required=False, choices=("down", "up")),
}

#: a cut gives exactly one of these: its hob speed, or its cutting speed (the hob's outside
#: diameter turns one into the other)
CUT_SPEED_KEYS = ("hob_speed_rpm", "cutting_speed_m_per_min")

CROWNING_KEYS: dict[str, Key] = {
    "amount_um": Key("float", rule=Range(0, 1000), unit="µm", doc="lead crowning C_beta per flank"),
}
TAPER_KEYS: dict[str, Key] = {"angle_deg": Key("float", rule=Range(-10, 10), unit="deg")}
DIAGONAL_KEYS: dict[str, Key] = {
    "shift_per_feed": Key(
        "float", rule=Range(-10, 10), unit="mm/mm", doc="mm of Y per mm of Z (diagonal hobbing)"
    )
}

SHIFT_STRATEGIES = ("per_part", "every_n_parts", "continuous", "diagonal")
SHIFT_KEYS: dict[str, Key] = {
    "strategy": Key(
        "str",
        choices=SHIFT_STRATEGIES,
        doc="how Y walks along the hob; the start comes from the hob state (docs/shop.md)",
    ),
    "step_mm": Key(
        "float",
        required=False,
        rule=Range(-1000, 1000),
        unit="mm",
        doc="Y per part (per_part, continuous: during the passes) or per every_parts parts",
    ),
    "every_parts": Key(
        "int", required=False, rule=Range(1, MAX_PARTS), doc="every_n_parts: parts at one Y position"
    ),
    "at_end": Key(
        "str",
        required=False,
        default="wrap",
        choices=("wrap", "stop"),
        doc="at the end of the usable length: wrap to its start, or stop with a prompt",
    ),
}

#: every declared table: (profile kind folder, table heading, keys), in README order
TABLES: tuple[tuple[str, str, dict[str, Key]], ...] = (
    ("gears", "[gear]", GEAR_KEYS),
    ("hobs", "[hob]", HOB_KEYS),
    ("machines", "[machine]", MACHINE_KEYS),
    ("machines", "[buses.NAME]", BUS_KEYS),
    ("machines", "[axes.L]", AXIS_KEYS),
    ("machines", "[monitor]", MONITOR_KEYS),
    ("machines", "[overrides]", OVERRIDE_KEYS),
    ("machines", "[probe]", PROBE_KEYS),
    ("jobs", "[job]", JOB_KEYS),
    ("jobs", "[[cuts]]", CUT_KEYS),
    ("jobs", "[crowning]", CROWNING_KEYS),
    ("jobs", "[taper]", TAPER_KEYS),
    ("jobs", "[diagonal]", DIAGONAL_KEYS),
    ("jobs", "[shift]", SHIFT_KEYS),
)
