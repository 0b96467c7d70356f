"""ISO 1328-1:2013 flank tolerance classes from the standard's tolerance formulae.

ISO 1328-1:2013, *Cylindrical gears -- ISO system of flank tolerance classification --
Part 1: Definitions and allowable values of deviations relevant to flanks of gear teeth*,
clause 5.3 gives each tolerance as a formula of the normal module ``m_n``, the reference
diameter ``d`` and the face width ``b`` (all mm) for class 5, times the step factor
``sqrt(2) ** (A - 5)`` for class ``A`` (1 finest ... 11 coarsest); in um:

====================  ====================================================  ==========
tolerance             class-5 value, um                                     formula
====================  ====================================================  ==========
single pitch f_pT     0.001 d + 0.4 m_n + 5                                 (5)
cumulative F_pT       0.002 d + 0.55 sqrt(d) + 0.7 m_n + 12                 (6)
profile slope f_HaT   0.4 m_n + 0.001 d + 4                                 (7)
profile form f_faT    0.55 m_n + 5                                          (8)
total profile F_aT    sqrt(f_HaT^2 + f_faT^2)                               (9)
helix slope f_HbT     0.05 sqrt(d) + 0.35 sqrt(b) + 4                       (10)
helix form f_fbT      0.07 sqrt(d) + 0.45 sqrt(b) + 4                       (11)
total helix F_bT      sqrt(f_HbT^2 + f_fbT^2)                               (12)
runout F_rT           0.9 F_pT                                              (annex)
====================  ====================================================  ==========

The formula numbers are those cited by public implementations of the 2013 edition (the
standard's text itself was not available to us); f_pT and f_faT agree between two
independent ones.

**Rounding (clause 5.2.3).**  A class's tolerance is computed from the formula and then
rounded: above 10 um to a whole um, from 5 to 10 um to 0.5 um, below 5 um to 0.1 um
(:func:`round_tolerance_um`, halves rounded up).  The rounding moves a tolerance by up to
0.5 um above 10 um, 0.25 um from 5 to 10 um and 0.05 um below 5 um.  Classes are graded
against the **rounded** tolerances (:func:`class_of`, :func:`tolerance_rounded_um`), as
the standard says; :func:`tolerance_um` is the unrounded formula and :func:`class_exact`
the fractional class from it.

The standard's range of application (5 <= z <= 1000, 5 <= d <= 15000 mm,
0.5 <= m_n <= 70 mm, 4 <= b <= 1200 mm, beta <= 45 deg) is checked by :func:`out_of_range`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

#: the finest and the coarsest flank tolerance class of ISO 1328-1:2013
CLASS_MIN, CLASS_MAX = 1, 11

_BASE: dict[str, Callable[[float, float, float], float]] = {
    "f_pT": lambda m, d, b: 0.001 * d + 0.4 * m + 5.0,
    "F_pT": lambda m, d, b: 0.002 * d + 0.55 * math.sqrt(d) + 0.7 * m + 12.0,
    "f_HaT": lambda m, d, b: 0.4 * m + 0.001 * d + 4.0,
    "f_faT": lambda m, d, b: 0.55 * m + 5.0,
    "f_HbT": lambda m, d, b: 0.05 * math.sqrt(d) + 0.35 * math.sqrt(b) + 4.0,
    "f_fbT": lambda m, d, b: 0.07 * math.sqrt(d) + 0.45 * math.sqrt(b) + 4.0,
}
_BASE["F_aT"] = lambda m, d, b: math.hypot(_BASE["f_HaT"](m, d, b), _BASE["f_faT"](m, d, b))
_BASE["F_bT"] = lambda m, d, b: math.hypot(_BASE["f_HbT"](m, d, b), _BASE["f_fbT"](m, d, b))
_BASE["F_rT"] = lambda m, d, b: 0.9 * _BASE["F_pT"](m, d, b)

#: measured quantity -> the tolerance that grades it
TOLERANCE_OF = {
    "f_pt": "f_pT",
    "F_p": "F_pT",
    "f_Ha": "f_HaT",
    "f_fa": "f_faT",
    "F_a": "F_aT",
    "f_Hb": "f_HbT",
    "f_fb": "f_fbT",
    "F_b": "F_bT",
    "F_r": "F_rT",
}


def tolerance_um(name: str, tolerance_class: float, m_n_mm: float, d_mm: float, b_mm: float) -> float:
    """The tolerance ``name`` (a key of the table above, e.g. ``"F_aT"``) for class ``A``, um."""
    if name not in _BASE:
        raise KeyError(f"unknown ISO 1328-1 tolerance {name!r} (known: {', '.join(sorted(_BASE))})")
    return _BASE[name](m_n_mm, d_mm, b_mm) * math.sqrt(2.0) ** (tolerance_class - 5)


#: the rule, as the report states it
ROUNDING_RULE = (
    "tolerances rounded per ISO 1328-1:2013 clause 5.2.3 (above 10 um to 1 um, 5 to 10 um to "
    "0.5 um, below 5 um to 0.1 um) and graded against the rounded values"
)


def round_tolerance_um(value_um: float) -> float:
    """A tolerance rounded as clause 5.2.3 says: above 10 um to a whole um, from 5 um to
    10 um to 0.5 um, below 5 um to 0.1 um; a half step rounds up."""
    step_tenths = 10 if value_um > 10.0 else 5 if value_um >= 5.0 else 1
    # count in tenths of a micrometre (rounded off float noise), so that 5.25 is a half step
    tenths = round(value_um * 10.0, 9)
    return math.floor(tenths / step_tenths + 0.5) * step_tenths / 10.0


def tolerance_rounded_um(name: str, tolerance_class: int, m_n_mm: float, d_mm: float, b_mm: float) -> float:
    """The tolerance ``name`` for class ``A`` as the standard tabulates it: the formula
    (:func:`tolerance_um`) rounded by :func:`round_tolerance_um`, um."""
    return round_tolerance_um(tolerance_um(name, tolerance_class, m_n_mm, d_mm, b_mm))


def class_of(measured: str, value_um: float, m_n_mm: float, d_mm: float, b_mm: float) -> int:
    """The finest class whose rounded tolerance (:func:`tolerance_rounded_um`) the
    measured deviation ``|value_um|`` meets; ``CLASS_MAX + 1`` (12) means worse than
    class 11."""
    name = TOLERANCE_OF[measured]
    v = abs(value_um)
    for a in range(CLASS_MIN, CLASS_MAX + 1):
        if v <= tolerance_rounded_um(name, a, m_n_mm, d_mm, b_mm) * (1 + 1e-12):
            return a
    return CLASS_MAX + 1


def class_exact(measured: str, value_um: float, m_n_mm: float, d_mm: float, b_mm: float) -> float:
    """The (fractional) class at which the tolerance equals the deviation:
    ``5 + 2 log2(|value| / T5)``; ``-inf`` for a zero deviation."""
    v = abs(value_um)
    if v == 0:
        return -math.inf
    return 5.0 + 2.0 * math.log2(v / tolerance_um(TOLERANCE_OF[measured], 5, m_n_mm, d_mm, b_mm))


def out_of_range(teeth: int, m_n_mm: float, d_mm: float, b_mm: float, helix_deg: float) -> list[str]:
    """The ways a gear lies outside ISO 1328-1:2013's range of application (empty if none)."""
    out = []
    if not 5 <= teeth <= 1000:
        out.append(f"z = {teeth} outside 5..1000")
    if not 5 <= d_mm <= 15000:
        out.append(f"d = {d_mm:g} mm outside 5..15000 mm")
    if not 0.5 <= m_n_mm <= 70:
        out.append(f"m_n = {m_n_mm:g} mm outside 0.5..70 mm")
    if not 4 <= b_mm <= 1200:
        out.append(f"b = {b_mm:g} mm outside 4..1200 mm")
    if abs(helix_deg) > 45:
        out.append(f"beta = {helix_deg:g} deg above 45 deg")
    return out
