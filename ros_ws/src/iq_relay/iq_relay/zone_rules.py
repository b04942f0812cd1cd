"""The quadrilateral's zone shapes for any line, by the setting rules of core/_settings.py.

The comment above QUAD_ZONE1 in iq_relay/core/_settings.py documents how the lab's zone shapes were set
(reactance-line tilts, right blinders, left blinder); QUAD_ZONE1/QUAD_ZONE2 hold what those rules gave for
the lab's 220 kV line and its sources. This module applies the same rules to any line, from what a
protection engineer has at hand: the line's sequence totals, the source behind the relay and (for a line
fed from both ends) the remote source, both as sequence impedances seen at their bus, the pre-fault export,
the design fault resistance, and the nominal voltage and power. `zone_rules` returns the five shape
settings of each zone with the raw figures before rounding, so that a relays file's header can state them
(scripts/settings --source-z1 ...). No ROS, no plant: the relay side is set from data sheets, not from the
simulator's network model (tests/test_architecture.py), so the faults are solved here with symmetrical
components, steady state, no line capacitance (the relays neglect it too).

The rules, step by step (the reasons are the ones core/_settings.py gives, in brief):

1. Rule points. A resistive fault's apparent impedance is m_f·Z1 + R_f·I_F/I_loop: the fault resistance
   is seen scaled and rotated by the ratio of the fault current to the relay's loop current. What matters
   for a zone is that ratio at the zone's edge, so each zone is set from faults at one point: zone 1 at
   its reach (0.8: faults just beyond it must not appear inside), zone 2 at the remote bus (1.0: the
   farthest point of the network these data describe; nothing beyond the remote bus is known).
2. Faults per loop type. Each loop type is set from the faults in which it is a faulted loop: the
   phase-to-phase (LL) loops from BC, the BC loop of BCG and ABCG; the ground (LG) loops from AG only,
   because the phase selection (QuadSettings.phase_selection) releases a ground loop in LG faults alone.
   R_f is in each faulted phase, 0 < R_f <= R_f,design.
3. Tilt. With power exported, the remote infeed lags the relay's current: arg(I_F/I_loop) < 0, and an
   external resistive fault would appear below a flat reactance line (overreach). The line is tilted down
   by the most negative arg(I_F/I_loop) over those faults, rounded up to 0.5 degrees. When no fault's ratio
   turns below the R axis (a radial line, or importing) the line stays flat: a tilt up would only lengthen
   the reach for resistive faults. A ground loop's ratio holds the line's k0 as well
   (I_loop = I_a + k0·3I0): on a radial line it is 1/(1 + k0), whose angle is -arg(1 + k0), below the
   axis when the line's Z0 is more inductive than its Z1, and then the rule tilts the ground loops' line
   by that angle even without an infeed.
4. Right blinders. The design fault resistance as the loop sees it at the rule point,
   max R_f·|I_F/I_loop| over the same faults, plus 20 % margin (fault-resistance estimate, arc
   elongation, phasor errors), rounded up to the blinder step. Each loop type has its own (r_ll_ohm,
   r_lg_ohm).
5. Left blinder. No fault resistance moves the impedance to the left of the line angle; the blinder only
   keeps solid faults on the line angle inside, with room for transient phasor errors: 20 % of the line's
   X1, rounded up to the left-blinder step. The same for both zones.
6. Load encroachment. The heaviest load, S at nominal voltage and unity power factor, appears at
   R_load = V²/S; a blinder is kept inside 0.8·R_load (20 % margin for overload and voltage dips). A rule
   value beyond it is capped there (rounded down to the step), and the result says so (`capped`).

Rounding steps. The lab's are 0.5 deg for the tilts, 5 ohm for the right blinders and 1 ohm for the left
one, for a line of |Z1| = 44 ohm. Angles are scale-free and keep their step; ohms are not: 5 ohm on a 2 km
4.16 kV feeder (|Z1| under 1 ohm) would be several times the whole line. So the ohm steps scale with the
line: the lab's steps times the number of the 1-2-5 series (..., 0.1, 0.2, 0.5, 1, 2, 5, ...) nearest (on
a log scale) to |Z1| / |Z1| of the lab line. The lab's line gives 1, its own steps exactly; a step stays a
round number an engineer types, within a factor of about 1.6 of the lab's fraction of the line's impedance.

Pre-fault load flow (two sources). |V| at the relay bus is the nominal voltage, the remote source's EMF is
1 pu behind Zr1 at angle 0, and P = export_pu·S flows from the relay bus into the line; Q follows. This is
the lab's own convention (grid_sim's test system: bus-1 voltage 1 pu, remote EMF 1 pu, P fixed), so the
lab's data reproduce the shipped settings: the relay sees its own bus at nominal voltage, the setting
condition, and the export fixes the load angle across line and remote source, which is what rotates the
remote infeed. Without a remote source (a radial line) the faults are solved at no load: the load current
and the load's share of the fault current are neglected (a load is a far higher impedance than a fault),
so I_F/I_loop has no infeed in it.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from iq_common.errors import LabError
from iq_relay.line import LAB_LINE

__all__ = ["ZoneRuleError", "ZoneShape", "ZoneRules", "zone_rules", "ohm_step_scale", "LAB_Z1_OHM",
           "ANGLE_STEP_DEG", "RIGHT_STEP_OHM", "LEFT_STEP_OHM", "RF_DESIGN_OHM", "SHAPE_NAMES"]

# The lab's line, for which the lab's ohm steps are meant (|Z1| = 44.06 ohm at 50 Hz).
LAB_Z1_OHM = complex(LAB_LINE.r1_ohm, 2.0 * math.pi * LAB_LINE.f_hz * LAB_LINE.l1_h)
ANGLE_STEP_DEG = 0.5  # tilts: rounded up to 0.5 deg at any scale
RIGHT_STEP_OHM = 5.0  # right blinders at the lab's scale
LEFT_STEP_OHM = 1.0  # left blinder at the lab's scale
RF_DESIGN_OHM = 15.0  # the lab's design fault resistance: the largest R_f of its fault matrix
MARGIN = 1.2  # right blinders: 20 % over the largest fault resistance as seen
LEFT_FRACTION = 0.2  # left blinder: 20 % of the line's X1
LOAD_FRACTION = 0.8  # blinders inside 0.8 of the load impedance V^2/S
ZONE1_POINT, ZONE2_POINT = 0.8, 1.0  # rule points: zone 1 at its reach, zone 2 at the remote bus
TILT_RANGE_DEG = 45.0  # ZoneSettings' range of a tilt
SHAPE_NAMES = ("tilt_deg", "tilt_lg_deg", "r_ll_ohm", "r_lg_ohm", "r_left_ohm")

# The loop types' own faults (fault type, loop), step 2 of the rules.
OWN_FAULTS = {"LL": (("BC", "BC"), ("BCG", "BC"), ("ABCG", "BC")), "LG": (("AG", "AG"),)}
_A = cmath.exp(2j * math.pi / 3.0)
# Phases a, b, c from the zero, positive and negative sequence.
_FORTESCUE = np.array([[1, 1, 1], [1, _A * _A, _A], [1, _A, _A * _A]])
_GRID = 401  # R_f samples over (0, R_f,design]; each extreme is then refined between its neighbours


class ZoneRuleError(LabError, ValueError):
    """Data the zone rules cannot use; the message names the value and why, `parameter` is its name."""

    def __init__(self, parameter: str, message: str) -> None:
        super().__init__(message)
        self.parameter = parameter


@dataclass(frozen=True)
class ZoneShape:
    """One zone's shape settings and the raw figures the rules gave before rounding."""

    rule_point: float  # m of the faults the zone is set from
    tilt_deg: float  # LL loops' reactance-line tilt
    tilt_lg_deg: float  # LG loops'
    r_ll_ohm: float
    r_lg_ohm: float
    r_left_ohm: float
    arg_ll_deg: float  # the most negative arg(I_F / I_loop) of the LL loops' own faults
    arg_lg_deg: float  # ... of the LG loops' (AG)
    seen_ll_ohm: float  # max R_f·|I_F / I_loop| of the LL loops' own faults (before the 20 % margin)
    seen_lg_ohm: float
    left_ohm: float  # 20 % of X1, before rounding
    capped: tuple[tuple[str, float, float], ...] = ()  # (setting, rule value, capped value)

    def settings(self) -> dict[str, float]:
        """The five shape settings, ZoneSettings' names."""
        return {name: float(getattr(self, name)) for name in SHAPE_NAMES}


@dataclass(frozen=True)
class ZoneRules:
    """zone1 and zone2 by the rules, with the data and steps they were derived with."""

    zone1: ZoneShape
    zone2: ZoneShape
    rf_design_ohm: float
    export_pu: float | None  # None: radial (no remote source)
    load_limit_ohm: float  # 0.8·V²/S
    right_step_ohm: float
    left_step_ohm: float
    angle_step_deg: float = ANGLE_STEP_DEG

    @property
    def radial(self) -> bool:
        return self.export_pu is None

    def values(self) -> dict[str, float]:
        """Flat settings, `zone1.tilt_deg` ...: what a relays file's quad takes."""
        return {f"{zone}.{name}": value for zone in ("zone1", "zone2")
                for name, value in getattr(self, zone).settings().items()}

    @property
    def capped(self) -> list[tuple[str, float, float]]:
        """(zone.setting, rule value, capped value) of every value the load-encroachment limit capped."""
        return [(f"{zone}.{name}", rule, cap) for zone in ("zone1", "zone2") for name, rule, cap in
                getattr(self, zone).capped]


def ohm_step_scale(z1_line_ohm: complex) -> float:
    """The number of the 1-2-5 series nearest |Z1| / |Z1 of the lab line| on a log scale (1 for the lab's line)."""
    ratio = abs(z1_line_ohm) / abs(LAB_Z1_OHM)
    decade = math.floor(math.log10(ratio))
    candidates = [c * 10.0**decade for c in (1.0, 2.0, 5.0, 10.0)]
    best = min(candidates, key=lambda c: abs(math.log10(c / ratio)))
    return float(f"{best:.12g}")  # 0.2, not 0.20000000000000001


def _round_up(x: float, step: float) -> float:
    # A relative tolerance keeps a figure that is a whole number of steps (to rounding error) where it is.
    return float(f"{math.ceil(x / step - 1e-9) * step:.12g}")


def _round_down(x: float, step: float) -> float:
    return float(f"{math.floor(x / step + 1e-9) * step:.12g}")


def _check_impedance(name: str, z: Any, *, line: bool) -> complex:
    try:
        z = complex(z)
    except (TypeError, ValueError):
        raise ZoneRuleError(name, f"{name} = {z!r}: expected a complex impedance R+jX in ohms") from None
    if not cmath.isfinite(z) or z.imag <= 0.0 or (z.real <= 0.0 if line else z.real < 0.0):
        need = "R > 0 and X > 0" if line else "R >= 0 and X > 0"
        raise ZoneRuleError(name, f"{name} = {z.real:g}{z.imag:+g}j ohm is out of range; allowed: {need}, "
                            "finite")
    return z


def _check_positive(name: str, value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ZoneRuleError(name, f"{name} = {value!r}: expected a number") from None
    if not (math.isfinite(value) and value > 0.0):
        raise ZoneRuleError(name, f"{name} = {value!r} is out of range; allowed: > 0, finite")
    return value


def _prefault(z1_line: complex, zr1: complex, v_phase: float, p_w: float) -> tuple[complex, complex]:
    """(V, I) at the relay bus: |V| nominal, remote EMF 1 pu at angle 0 behind zr1, P into the line."""
    z_path = z1_line + zr1
    theta = cmath.phase(z_path)
    e_remote = v_phase + 0j

    def current(delta: float) -> complex:
        return (cmath.rect(v_phase, delta) - e_remote) / z_path

    def mismatch(delta: float) -> float:
        return 3.0 * (cmath.rect(v_phase, delta) * current(delta).conjugate()).real - p_w

    # P rises monotonically with the load angle from delta = -theta (its least) to pi - theta (the static limit).
    lo, hi = -theta, math.pi - theta
    if not mismatch(lo) <= 0.0 <= mismatch(hi):
        p_max = mismatch(hi) + p_w
        raise ZoneRuleError("export_pu", f"export_pu: no pre-fault load flow carries {p_w / 1e6:.6g} MW over the "
                            f"line and the remote source (its limit is {p_max / 1e6:.6g} MW at nominal voltage)")
    delta = brentq(mismatch, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    return cmath.rect(v_phase, delta), current(delta)


@dataclass(frozen=True)
class _Network:
    """The sequence networks: source at the relay bus, the line, the remote source (None: radial)."""

    z_line: dict[int, complex]
    z_send: dict[int, complex]
    z_remote: dict[int, complex] | None
    v_pre: complex
    i_pre: complex

    @property
    def k0(self) -> complex:
        return (self.z_line[0] - self.z_line[1]) / (3.0 * self.z_line[1])

    def infeed_ratio(self, fault_type: str, loop: str, m: float, r_f: np.ndarray) -> np.ndarray:
        """I_F / I_loop of the relay's loop for a fault at m through R_f (in each faulted phase): the loop sees
        Z = m·Z1 + R_f·I_F / I_loop, I_F the loop's current into the fault (I_Fa for AG, I_Fb − I_Fc for BC).
        Formed from the currents, not as Z_loop − m·Z1, which would cancel to noise as R_f → 0."""
        zl = self.z_line
        local = {k: self.z_send[k] + m * zl[k] for k in (0, 1, 2)}
        if self.z_remote is None:  # radial: every sequence current of the fault comes from the relay's side
            z_th, share = local, {0: 1.0 + 0j, 1: 1.0 + 0j, 2: 1.0 + 0j}
        else:
            remote = {k: self.z_remote[k] + (1.0 - m) * zl[k] for k in (0, 1, 2)}
            z_th = {k: local[k] * remote[k] / (local[k] + remote[k]) for k in (0, 1, 2)}
            share = {k: remote[k] / (local[k] + remote[k]) for k in (0, 1, 2)}
        v_f = self.v_pre - m * zl[1] * self.i_pre  # pre-fault voltage at the fault
        z1, z2, z0 = (z_th[k] + r_f for k in (1, 2, 0))  # R_f in each faulted phase adds to every sequence
        zero = np.zeros_like(z1)
        if fault_type == "AG":  # the three networks in series
            i1 = v_f / (z1 + z2 + z0)
            i_f = (i1, i1, i1)
        elif fault_type == "BC":  # positive and negative in parallel
            i1 = v_f / (z1 + z2)
            i_f = (zero, i1, -i1)
        elif fault_type == "BCG":  # positive in series with negative ‖ zero
            i1 = v_f / (z1 + z2 * z0 / (z2 + z0))
            i_f = (-i1 * z2 / (z2 + z0), i1, -i1 * z0 / (z2 + z0))
        elif fault_type == "ABCG":  # positive sequence alone
            i_f = (zero, v_f / z1, zero)
        else:
            raise ValueError(f"no sequence connection for {fault_type!r}")
        # The relay's currents: the pre-fault load plus the fault's share from the relay's side (current divider).
        i = _FORTESCUE @ np.array([i_f[0] * share[0], self.i_pre + i_f[1] * share[1], i_f[2] * share[2]])
        fault = _FORTESCUE @ np.array(i_f)
        if loop == "AG":
            return np.asarray(fault[0] / (i[0] + self.k0 * i.sum(axis=0)))
        if loop == "BC":
            return np.asarray((fault[1] - fault[2]) / (i[1] - i[2]))
        raise ValueError(f"no loop {loop!r}")


def _extreme(f: Any, r_design: float, sign: float) -> float:
    """The least of sign·f(R_f) over 0 < R_f <= r_design: a grid, then refined between the best point's
    neighbours (the end points included: R_f → 0 is sampled at 1e-9 of the design value)."""
    t = np.linspace(0.0, 1.0, _GRID)
    t[0] = 1e-9
    values = sign * f(t * r_design)
    k = int(np.argmin(values))
    best = float(values[k])
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, _GRID - 1)]
    found = minimize_scalar(lambda x: float(sign * f(np.array([x * r_design]))[0]), bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-12})
    return sign * min(best, float(found.fun))


def _zone(net: _Network, m: float, r_design: float, steps: tuple[float, float], limit: float,
          x1: float) -> ZoneShape:
    right_step, left_step = steps
    figures: dict[str, tuple[float, float]] = {}
    for loop_type, faults in OWN_FAULTS.items():
        args: list[float] = []
        seens: list[float] = []
        for fault_type, loop in faults:
            def ratio_deg(r: np.ndarray, ft: str = fault_type, lp: str = loop) -> np.ndarray:
                return np.degrees(np.angle(net.infeed_ratio(ft, lp, m, r)))

            def seen_ohm(r: np.ndarray, ft: str = fault_type, lp: str = loop) -> np.ndarray:
                return r * np.abs(net.infeed_ratio(ft, lp, m, r))

            args.append(_extreme(ratio_deg, r_design, 1.0))
            seens.append(_extreme(seen_ohm, r_design, -1.0))
        figures[loop_type] = (min(args), max(seens))
    values: dict[str, float] = {}
    for loop_type, tilt_name, r_name in (("LL", "tilt_deg", "r_ll_ohm"), ("LG", "tilt_lg_deg", "r_lg_ohm")):
        arg, seen = figures[loop_type]
        tilt = max(0.0, _round_up(-arg, ANGLE_STEP_DEG))  # step 3: down by the most negative angle, never up
        if tilt > TILT_RANGE_DEG:
            raise ZoneRuleError("tilt", f"the {loop_type} loops' tilt at m = {m:g} would be {-arg:.2f} deg, beyond "
                                f"the element's {TILT_RANGE_DEG:g} deg: an infeed this strong needs another scheme")
        values[tilt_name] = tilt
        values[r_name] = _round_up(MARGIN * seen, right_step)  # step 4
    left = LEFT_FRACTION * x1
    values["r_left_ohm"] = _round_up(left, left_step)  # step 5
    capped = []
    for name, step in (("r_ll_ohm", right_step), ("r_lg_ohm", right_step), ("r_left_ohm", left_step)):
        if values[name] > limit:  # step 6
            cap = _round_down(limit, step)
            cap = cap if cap > 0.0 else limit
            capped.append((name, values[name], cap))
            values[name] = cap
    return ZoneShape(rule_point=m, arg_ll_deg=figures["LL"][0], arg_lg_deg=figures["LG"][0],
                     seen_ll_ohm=figures["LL"][1], seen_lg_ohm=figures["LG"][1], left_ohm=left,
                     capped=tuple(capped), **values)


def zone_rules(z1_line_ohm: complex, z0_line_ohm: complex, *, zs1_ohm: complex, zs0_ohm: complex,
               v_nominal_ll_v: float, s_nominal_va: float, zr1_ohm: complex | None = None,
               zr0_ohm: complex | None = None, export_pu: float = 1.0, rf_design_ohm: float = RF_DESIGN_OHM,
               zone1_point: float = ZONE1_POINT) -> ZoneRules:
    """Zone 1 and zone 2 shapes by the rules above.

    z1/z0_line_ohm: the protected line's sequence totals at its nominal frequency; zs1/zs0_ohm: the source
    behind the relay as seen at the relay bus (its zero sequence: what feeds earth-fault current there, e.g.
    a Δ/Y0 transformer's leakage); zr1/zr0_ohm: the remote source at the far bus, both or neither (neither:
    a radial line, set at no load); export_pu: P from the relay bus into the line, pu of s_nominal_va (two
    sources only; a radial line is set at no load); zone1_point: zone 1's reach (its rule point). Impedances
    in primary ohms. ZoneRuleError (its `parameter` names the argument) for data the rules cannot use."""
    z1 = _check_impedance("z1_line_ohm", z1_line_ohm, line=True)
    z0 = _check_impedance("z0_line_ohm", z0_line_ohm, line=True)
    zs1 = _check_impedance("zs1_ohm", zs1_ohm, line=False)
    zs0 = _check_impedance("zs0_ohm", zs0_ohm, line=False)
    if (zr1_ohm is None) != (zr0_ohm is None):
        raise ZoneRuleError("zr0_ohm", "zr1_ohm and zr0_ohm: give both of the remote source's sequence impedances, "
                            "or neither")
    v_nominal = _check_positive("v_nominal_ll_v", v_nominal_ll_v)
    s_nominal = _check_positive("s_nominal_va", s_nominal_va)
    r_design = _check_positive("rf_design_ohm", rf_design_ohm)
    try:
        zone1_point = float(zone1_point)
    except (TypeError, ValueError):
        raise ZoneRuleError("zone1_point", f"zone1_point = {zone1_point!r}: expected a number") from None
    if not (0.0 < zone1_point < ZONE2_POINT):
        raise ZoneRuleError("zone1_point", f"zone1_point = {zone1_point!r} is out of range; allowed: "
                            f"(0, {ZONE2_POINT:g}) of the line")
    v_phase = v_nominal / math.sqrt(3.0)
    z_remote: dict[int, complex] | None
    if zr1_ohm is None:
        z_remote, v_pre, i_pre, export = None, complex(v_phase), 0j, None
    else:
        zr1 = _check_impedance("zr1_ohm", zr1_ohm, line=False)
        zr0 = _check_impedance("zr0_ohm", zr0_ohm, line=False)
        try:
            export = float(export_pu)
        except (TypeError, ValueError):
            raise ZoneRuleError("export_pu", f"export_pu = {export_pu!r}: expected a number") from None
        if not math.isfinite(export):
            raise ZoneRuleError("export_pu", f"export_pu = {export!r} is out of range; allowed: a finite number")
        z_remote = {1: zr1, 2: zr1, 0: zr0}
        v_pre, i_pre = _prefault(z1, zr1, v_phase, export * s_nominal)
    net = _Network(z_line={1: z1, 2: z1, 0: z0}, z_send={1: zs1, 2: zs1, 0: zs0}, z_remote=z_remote,
                   v_pre=v_pre, i_pre=i_pre)
    scale = ohm_step_scale(z1)
    steps = (float(f"{RIGHT_STEP_OHM * scale:.12g}"), float(f"{LEFT_STEP_OHM * scale:.12g}"))
    limit = LOAD_FRACTION * v_nominal**2 / s_nominal
    zones = [_zone(net, m, r_design, steps, limit, z1.imag) for m in (zone1_point, ZONE2_POINT)]
    return ZoneRules(zone1=zones[0], zone2=zones[1], rf_design_ohm=r_design, export_pu=export,
                     load_limit_ohm=limit, right_step_ohm=steps[0], left_step_ohm=steps[1])
