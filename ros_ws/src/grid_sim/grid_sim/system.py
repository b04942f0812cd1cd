"""The studied test system of SPEC §1: data, per-unit bases and the pre-fault load flow.

One place for every physical parameter of the study; the EMT simulator, the
analytical IQ network and the relay setting defaults all read it from here.
Phasors are RMS, phase-to-ground, phase a, on the 220 kV side, in V, A and Ω.
No ROS import.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

__all__ = [
    "LineData",
    "TestSystem",
    "OperatingPoint",
    "operating_point",
    "DEFAULT_SYSTEM",
    "ZONE1_REACH",
]


@dataclass(frozen=True)
class LineData:
    """Transposed overhead line, sequence data per km (SPEC §1 table).

    Positive sequence: CIGRE HV European 220 kV benchmark line (CIGRE TB 575);
    zero sequence: typical values for such a line, as SPEC §1 gives them.
    """

    r1_ohm_per_km: float = 0.0714
    l1_h_per_km: float = 1.384e-3
    c1_f_per_km: float = 8.30e-9
    r0_ohm_per_km: float = 0.30
    l0_h_per_km: float = 4.138e-3
    c0_f_per_km: float = 5.5e-9
    length_km: float = 100.0

    def __post_init__(self) -> None:
        for name in ("r1_ohm_per_km", "l1_h_per_km", "r0_ohm_per_km", "l0_h_per_km", "length_km"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"LineData.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("c1_f_per_km", "c0_f_per_km"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"LineData.{name} must be >= 0, got {getattr(self, name)!r}")

    # Line totals, the quantities a distance relay is set with.
    @property
    def r1_ohm(self) -> float:
        return self.r1_ohm_per_km * self.length_km

    @property
    def l1_h(self) -> float:
        return self.l1_h_per_km * self.length_km

    @property
    def r0_ohm(self) -> float:
        return self.r0_ohm_per_km * self.length_km

    @property
    def l0_h(self) -> float:
        return self.l0_h_per_km * self.length_km

    def z1_ohm(self, f_hz: float) -> complex:
        return complex(self.r1_ohm, 2.0 * math.pi * f_hz * self.l1_h)

    def z0_ohm(self, f_hz: float) -> complex:
        return complex(self.r0_ohm, 2.0 * math.pi * f_hz * self.l0_h)

    def without_shunt(self) -> "LineData":
        """The same line with its capacitance removed (what the closed forms assume)."""
        return replace(self, c1_f_per_km=0.0, c0_f_per_km=0.0)

    def abcd(self, f_hz: float, fraction: float = 1.0) -> tuple[complex, complex, complex, complex]:
        """Exact distributed-line (hyperbolic) two-port of `fraction` of the line, positive sequence.

        [V_send, I_send] = [[A, B], [C, D]] [V_recv, I_recv], I_recv leaving the receiving end.
        """
        w = 2.0 * math.pi * f_hz
        z = complex(self.r1_ohm_per_km, w * self.l1_h_per_km)
        y = complex(0.0, w * self.c1_f_per_km)
        ell = self.length_km * fraction
        if y == 0:
            return 1.0 + 0j, z * ell, 0j, 1.0 + 0j
        gamma = cmath.sqrt(z * y)
        zc = cmath.sqrt(z / y)
        a = cmath.cosh(gamma * ell)
        return a, zc * cmath.sinh(gamma * ell), cmath.sinh(gamma * ell) / zc, a


@dataclass(frozen=True)
class TestSystem:
    """SPEC §1: sending source, Δ/Y0 transformer, relay at bus 1, line, remote Thevenin grid."""

    __test__ = False  # not a pytest test class despite its name

    f_hz: float = 50.0  # SPEC §1
    s_base_va: float = 300e6  # SPEC §1: 300 MW nominal source, 300 MVA base
    v_base_ll_v: float = 220e3  # SPEC §1: line side base
    v_source_ll_v: float = 66e3  # SPEC §1: inverter side of the Δ/Y0 transformer
    line: LineData = field(default_factory=LineData)
    sir_source: float = 0.3  # SPEC §1: |Zs| / |Z_line1|
    sir_grid: float = 0.3  # SPEC §1: |Zg| / |Z_line1|, homogeneous (line angle)
    # SPEC §1: "leakage negligible (model it as a very small leakage, e.g. 0.1 %)".
    transformer_leakage_pu: float = 0.001
    p_prefault_pu: float = 1.0  # SPEC §1: 300 MW from bus 1 into the line
    v_bus1_pu: float = 1.0  # SPEC §1
    e_grid_pu: float = 1.0  # SPEC §1: remote EMF 1.0 pu ∠0
    i_limit_pu: float = 1.2  # SPEC §1: both GFM limiters aim at 1.2 pu
    # Not in SPEC (only the EMT needs it, for unbalanced faults): the grid's zero-sequence
    # impedance. Assumed homogeneous in the zero sequence too, |Zg0| = 0.3 |Z_line0| at the
    # line's zero-sequence angle, so the remote infeed has the line's own k0.
    sir_grid0: float = 0.3

    def __post_init__(self) -> None:
        for name in ("f_hz", "s_base_va", "v_base_ll_v", "v_source_ll_v", "sir_source", "sir_grid",
                     "v_bus1_pu", "e_grid_pu", "i_limit_pu", "sir_grid0"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"TestSystem.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 < self.transformer_leakage_pu < 0.2:
            raise ValueError(f"TestSystem.transformer_leakage_pu must be in (0, 0.2), got {self.transformer_leakage_pu!r}")

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.f_hz

    @property
    def z_base_ohm(self) -> float:
        return self.v_base_ll_v**2 / self.s_base_va

    @property
    def i_base_a(self) -> float:
        """RMS line current base on the 220 kV side."""
        return self.s_base_va / (math.sqrt(3.0) * self.v_base_ll_v)

    @property
    def v_base_phase_v(self) -> float:
        """RMS phase-to-ground voltage base on the 220 kV side."""
        return self.v_base_ll_v / math.sqrt(3.0)

    @property
    def z_line1_ohm(self) -> complex:
        return self.line.z1_ohm(self.f_hz)

    @property
    def z_line0_ohm(self) -> complex:
        return self.line.z0_ohm(self.f_hz)

    @property
    def line_angle_rad(self) -> float:
        return cmath.phase(self.z_line1_ohm)

    @property
    def z_source_ohm(self) -> complex:
        """Sending source impedance referred to 220 kV, at the line angle (SPEC §1)."""
        return cmath.rect(self.sir_source * abs(self.z_line1_ohm), self.line_angle_rad)

    @property
    def z_grid_ohm(self) -> complex:
        """Remote Thevenin impedance at the line angle (SPEC §1: homogeneous system)."""
        return cmath.rect(self.sir_grid * abs(self.z_line1_ohm), self.line_angle_rad)

    @property
    def z_grid0_ohm(self) -> complex:
        """Remote Thevenin zero-sequence impedance (assumption, see sir_grid0)."""
        return cmath.rect(self.sir_grid0 * abs(self.z_line0_ohm), cmath.phase(self.z_line0_ohm))

    @property
    def z_transformer_ohm(self) -> complex:
        """Δ/Y0 leakage referred to 220 kV; purely inductive (copper loss negligible at this size)."""
        return complex(0.0, self.transformer_leakage_pu * self.z_base_ohm)

    def without_shunt(self) -> "TestSystem":
        return replace(self, line=self.line.without_shunt())


@dataclass(frozen=True)
class OperatingPoint:
    """Pre-fault steady state, phase a phasors (RMS, 220 kV side)."""

    v_bus1: complex  # V, relay voltage
    i_bus1: complex  # A, relay current, bus 1 into the line
    v_bus2: complex  # V
    e_grid: complex  # V, remote EMF (angle 0 by definition)
    e_source: complex  # V, sending EMF behind Zs + transformer leakage, referred to 220 kV
    p_bus1_w: float  # three-phase active power into the line at bus 1
    q_bus1_var: float

    def v_line(self, system: TestSystem, m: float) -> complex:
        """Pre-fault voltage at distance m (per unit of length) along the line."""
        a, b, c, d = system.line.abcd(system.f_hz, m)
        # [V1, I1] = [[A, B], [C, D]] [V_m, I_m] and AD - BC = 1 (reciprocal two-port).
        return d * self.v_bus1 - b * self.i_bus1


def _bisect(f: Callable[[float], float], lo: float, hi: float, xtol: float = 1e-15) -> float:
    """The root of f in [lo, hi] (f changes sign there) to xtol: bisection, about 50 halvings of a 1.5 rad
    bracket, cheap beside a simulation and without importing scipy.optimize (a third of a second)."""
    f_lo = f(lo)
    while hi - lo > xtol:
        mid = 0.5 * (lo + hi)
        f_mid = f(mid)
        if f_mid == 0.0:
            return mid
        if (f_mid < 0.0) == (f_lo < 0.0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def operating_point(system: TestSystem) -> OperatingPoint:
    """Load flow: |V_bus1| and P into the line fixed, remote EMF 1∠0; solved for the angle of V_bus1.

    The line enters with its exact distributed model (its capacitance included
    unless the system was built `without_shunt()`), so the EMT run-in and this
    solution describe the same steady state.
    """
    a, b, c, d = system.line.abcd(system.f_hz)
    zg = system.z_grid_ohm
    eg = system.e_grid_pu * system.v_base_phase_v + 0j
    v1_mag = system.v_bus1_pu * system.v_base_phase_v

    def state(delta: float) -> tuple[complex, complex, complex]:
        v1 = cmath.rect(v1_mag, delta)
        # V1 = A V2 + B I2 with I2 = (V2 - Eg)/Zg leaving bus 2 towards the grid.
        v2 = (v1 + b * eg / zg) / (a + b / zg)
        i2 = (v2 - eg) / zg
        i1 = c * v2 + d * i2
        return v1, i1, v2

    def p_mismatch(delta: float) -> float:
        v1, i1, _ = state(delta)
        return 3.0 * (v1 * i1.conjugate()).real - system.p_prefault_pu * system.s_base_va

    # P rises monotonically with the load angle up to the static stability limit (< 90°); a flow below the
    # one at 0° (a reverse flow, bus 1 importing, or none: the line's losses make P(0°) slightly positive)
    # has its angle on the other side of the remote EMF's.
    at_zero = p_mismatch(0.0)
    edge = math.radians(89.0) if at_zero < 0.0 else -math.radians(89.0)
    at_edge = p_mismatch(edge)
    if at_zero * at_edge > 0.0:
        most = at_edge / system.s_base_va + system.p_prefault_pu
        raise ValueError(f"no pre-fault operating point: P = {system.p_prefault_pu:g} pu is beyond what the line "
                         f"and the grid carry at |V_bus1| = {system.v_bus1_pu:g} pu ({most:.2f} pu at a load angle "
                         f"of {math.degrees(edge):.0f}°; SIR_g {system.sir_grid:g}, {system.line.length_km:g} km)")
    delta = _bisect(p_mismatch, min(0.0, edge), max(0.0, edge))
    v1, i1, v2 = state(delta)
    s1 = 3.0 * v1 * i1.conjugate()
    e_source = v1 + (system.z_source_ohm + system.z_transformer_ohm) * i1
    return OperatingPoint(v_bus1=v1, i_bus1=i1, v_bus2=v2, e_grid=eg, e_source=e_source,
                          p_bus1_w=s1.real, q_bus1_var=s1.imag)


DEFAULT_SYSTEM = TestSystem()

# SPEC §1: the zone-1 reach of both relays, per unit of line length; cases are judged against it.
ZONE1_REACH = 0.8
