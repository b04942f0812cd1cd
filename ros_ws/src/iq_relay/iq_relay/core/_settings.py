"""Relay settings as validated, immutable objects.

A relay is set with line totals (R1, L1, R0, L0 in Ω and H), its sampling
rate and its element settings; every value is checked when the object is
built, and a value out of range raises `SettingError` naming the setting and
the allowed range. `from_line` builds the defaults of SPEC §2–§4 from a
`iq_relay.line.ProtectedLine`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ._errors import SettingError

__all__ = [
    "FrontEndSettings",
    "TD21Settings",
    "ZoneSettings",
    "QuadSettings",
    "CRITERIA",
]

# Trip criteria of the TD21 element (SPEC §3).
CRITERIA = ("time", "threshold")

# After construction or reset the Butterworth filter starts from rest; its
# slowest pole pair (real part ω_c / 2 at 450 Hz, τ ≈ 0.7 ms) has decayed by
# e^-14 after 10 ms, so data from then on is treated as settled.
FILTER_SETTLE_S = 0.010


def _settle_samples(fs_hz: float) -> int:
    return int(math.ceil(FILTER_SETTLE_S * fs_hz))


def _lowpass_sos(fs_hz: float, cutoff_hz: float) -> np.ndarray:
    """SPEC §2: 3rd-order Butterworth low-pass (the same anti-aliasing filter for both elements), as
    second-order sections: scipy.signal.butter(3, cutoff_hz, fs=fs_hz, output="sos") computed the same way
    (prototype poles, pre-warped bilinear transform, scipy's zpk2sos pairing and order) with numpy alone:
    scipy.signal costs half a second to import in every relay process. tests/test_td21.py holds the two
    equal within an ulp."""
    fs = 2.0  # the normalised rate scipy designs at
    warped = 2.0 * fs * math.tan(math.pi * (2.0 * cutoff_hz / fs_hz) / fs)
    poles = -np.exp(1j * math.pi * np.arange(-2, 3, 2) / 6.0) * warped
    p_z = (2.0 * fs + poles) / (2.0 * fs - poles)
    k = warped**3 * np.real(1.0 / np.prod(2.0 * fs - poles))
    pair, real = p_z[0], p_z[1].real
    if not abs(1.0 - abs(pair)) < abs(1.0 - abs(real)):  # zpk2sos would order the sections otherwise
        from scipy.signal import butter

        return np.asarray(butter(3, cutoff_hz, btype="low", fs=fs_hz, output="sos"))
    a_pair = np.poly([pair, np.conj(pair)]).real
    # The pair, nearest the unit circle, takes the two zeros nearest it among the three at -1 and the one
    # zpk2sos pads at the origin; the real pole's section (first, with the gain) the other two.
    if abs(pair + 1.0) < abs(pair):
        return np.array([[k, k, 0.0, 1.0, -real, 0.0], [1.0, 2.0, 1.0, *a_pair]])
    return np.array([[k, 2.0 * k, k, 1.0, -real, 0.0], [1.0, 1.0, 0.0, *a_pair]])


def _require(ok: bool, owner: str, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise SettingError(f"{owner}.{name} = {value!r} is out of range; allowed: {allowed}")


def _samples_per_cycle(owner: str, fs_hz: float, f_hz: float) -> int:
    _require(f_hz > 0.0 and math.isfinite(f_hz), owner, "f_hz", f_hz, "> 0")
    _require(fs_hz > 0.0 and math.isfinite(fs_hz), owner, "fs_hz", fs_hz, "> 0")
    ratio = fs_hz / f_hz
    n = round(ratio)
    # The p-cycle memory and the full-cycle DFT need a whole number of samples a cycle.
    _require(n >= 8 and abs(ratio - n) <= 1e-9 * ratio, owner, "fs_hz", fs_hz,
             f"an integer multiple (>= 8) of f_hz = {f_hz!r}")
    return int(n)


def _check_line(owner: str, s: Any) -> None:
    for name in ("r1_ohm", "l1_h", "r0_ohm", "l0_h"):
        value = getattr(s, name)
        _require(value > 0.0 and math.isfinite(value), owner, name, value, "> 0 (line total)")


def _check_lowpass(owner: str, cutoff_hz: float, f_hz: float, fs_hz: float) -> None:
    # Below Nyquist, and above the fundamental so the phasors are not attenuated away.
    _require(f_hz < cutoff_hz < 0.5 * fs_hz, owner, "cutoff_hz", cutoff_hz,
             f"({f_hz!r}, {0.5 * fs_hz!r}) Hz, between f_hz and fs_hz / 2")


@dataclass(frozen=True)
class FrontEndSettings:
    """Front end of SPEC §2–§3: low-pass filter, p-cycle memory, disturbance detector."""

    fs_hz: float
    dv_pickup_v: float  # disturbance detector: |Δv| of any phase above this (V, instantaneous)
    di_pickup_a: float  # ... or |Δi| of any phase above this (A, instantaneous)
    f_hz: float = 50.0  # SPEC §1
    cutoff_hz: float = 450.0  # SPEC §2
    p_cycles: int = 2  # SPEC §2
    freeze_memory: bool = True  # SPEC §3: freeze on by default
    # Frozen memory repeats the pre-fault cycles; it drifts in phase from the
    # real pre-fault voltage when the frequency moves (a GFM's droop does). At
    # |Δf| ≤ 0.5 Hz, 60 ms keeps that drift ≤ 11°, and still gives the 10 ms
    # time criterion two and a half cycles more than the 2-cycle live memory.
    hold_time_s: float = 0.060
    # The detector fires a few samples after inception (filter group delay
    # ≈ 0.4 ms at 450 Hz plus the rise to the pickup); the frozen cycles end
    # this long before detection so that no fault sample enters the reference.
    guard_s: float = 0.001

    def __post_init__(self) -> None:
        owner = type(self).__name__
        self.samples_per_cycle  # noqa: B018 (reading the property validates fs_hz and f_hz)
        _check_lowpass(owner, self.cutoff_hz, self.f_hz, self.fs_hz)
        _require(isinstance(self.p_cycles, (int, np.integer)) and self.p_cycles >= 1,
                 owner, "p_cycles", self.p_cycles, "integer >= 1")
        for name in ("dv_pickup_v", "di_pickup_a", "hold_time_s"):
            value = getattr(self, name)
            _require(value > 0.0 and math.isfinite(value), owner, name, value, "> 0")
        _require(2 <= round(self.guard_s * self.fs_hz) < self.memory_samples, owner, "guard_s",
                 self.guard_s, f"[{2 / self.fs_hz!r}, {self.p_cycles / self.f_hz!r}) s "
                 "(at least 2 samples, less than the memory)")
        _require(self.hold_samples >= 1, owner, "hold_time_s", self.hold_time_s, ">= one sample")

    @cached_property
    def samples_per_cycle(self) -> int:
        return _samples_per_cycle(type(self).__name__, self.fs_hz, self.f_hz)

    @cached_property
    def memory_samples(self) -> int:
        return self.p_cycles * self.samples_per_cycle

    @cached_property
    def guard_samples(self) -> int:
        return int(round(self.guard_s * self.fs_hz))

    @cached_property
    def hold_samples(self) -> int:
        return int(round(self.hold_time_s * self.fs_hz))

    @cached_property
    def arm_samples(self) -> int:
        """Samples after reset before the memory holds settled data (+2 for the central difference)."""
        return _settle_samples(self.fs_hz) + self.memory_samples + 2

    @cached_property
    def sos(self) -> np.ndarray:
        return _lowpass_sos(self.fs_hz, self.cutoff_hz)

    @cached_property
    def detector_thresholds(self) -> np.ndarray:
        """Per channel va, vb, vc, ia, ib, ic."""
        return np.array([self.dv_pickup_v] * 3 + [self.di_pickup_a] * 3)


@dataclass(frozen=True)
class TD21Settings:
    """Time-domain incremental-quantity distance element (SPEC §3), six loops."""

    r1_ohm: float  # line totals, positive and zero sequence
    l1_h: float
    r0_ohm: float
    l0_h: float
    fs_hz: float
    dv_pickup_v: float
    di_pickup_a: float
    e_threshold_vs: float  # threshold criterion E_th (V·s)
    f_hz: float = 50.0
    reach: float = 0.8  # SPEC §1: m = 0.8 of the line
    k_restraint: float = 1.0  # SPEC §3: K ≥ 1, default 1.0
    p_cycles: int = 2  # SPEC §2
    t_trip_s: float = 0.010  # SPEC §3: time-based criterion, one 100 Hz ripple period
    criterion: str = "time"  # SPEC §3: which criterion the node publishes as the trip
    cutoff_hz: float = 450.0
    freeze_memory: bool = True
    hold_time_s: float = FrontEndSettings.hold_time_s
    guard_s: float = FrontEndSettings.guard_s

    def __post_init__(self) -> None:
        owner = type(self).__name__
        _check_line(owner, self)
        _require(0.0 < self.reach < 1.5, owner, "reach", self.reach, "(0, 1.5) of the line")
        _require(self.k_restraint >= 1.0 and math.isfinite(self.k_restraint), owner, "k_restraint",
                 self.k_restraint, ">= 1")
        _require(self.t_trip_s > 0.0 and math.isfinite(self.t_trip_s), owner, "t_trip_s",
                 self.t_trip_s, "> 0")
        _require(self.e_threshold_vs > 0.0 and math.isfinite(self.e_threshold_vs), owner,
                 "e_threshold_vs", self.e_threshold_vs, "> 0")
        _require(self.criterion in CRITERIA, owner, "criterion", self.criterion, f"one of {CRITERIA}")
        self.frontend  # noqa: B018 (reading the property validates the front-end part)
        _require(self.trip_samples >= 1, owner, "t_trip_s", self.t_trip_s, ">= one sample period")

    @cached_property
    def frontend(self) -> FrontEndSettings:
        return FrontEndSettings(
            fs_hz=self.fs_hz, dv_pickup_v=self.dv_pickup_v, di_pickup_a=self.di_pickup_a,
            f_hz=self.f_hz, cutoff_hz=self.cutoff_hz, p_cycles=self.p_cycles,
            freeze_memory=self.freeze_memory, hold_time_s=self.hold_time_s, guard_s=self.guard_s)

    @cached_property
    def drop_coefficients(self) -> np.ndarray:
        """m R1, m (R0 − R1), m L1, m (L0 − L1) of the reach-point drop (SPEC §3), and K."""
        m = self.reach
        return np.array([m * self.r1_ohm, m * (self.r0_ohm - self.r1_ohm), m * self.l1_h,
                         m * (self.l0_h - self.l1_h), self.k_restraint])

    @cached_property
    def trip_samples(self) -> int:
        # The sum must be above zero for this many consecutive samples.
        return int(math.ceil(self.t_trip_s * self.fs_hz - 1e-9))

    @classmethod
    def from_line(cls, line: Any, fs_hz: float, *, f_hz: float = 50.0, v_nominal_ll_v: float = 220e3,
                  s_nominal_va: float = 300e6, **overrides: Any) -> "TD21Settings":
        """Defaults of SPEC §3 for a `LineData`-like line at nominal voltage and power."""
        v_peak = math.sqrt(2.0 / 3.0) * v_nominal_ll_v
        i_peak = math.sqrt(2.0) * s_nominal_va / (math.sqrt(3.0) * v_nominal_ll_v)
        values: dict[str, Any] = dict(
            r1_ohm=line.r1_ohm, l1_h=line.l1_h, r0_ohm=line.r0_ohm, l0_h=line.l0_h,
            fs_hz=fs_hz, f_hz=f_hz,
            # Detector: 5 % of the nominal peak voltage or 10 % of the nominal
            # peak current in two cycles is far above measurement noise and far
            # above what load changes do in 40 ms, and below the increments
            # of any fault of interest (a current-limited GFM moves the current
            # little but the voltage a lot, hence the lower voltage pickup).
            dv_pickup_v=0.05 * v_peak, di_pickup_a=0.10 * i_peak,
            # E_th: an average excess of ψ_op over ψ_rst of 10 % of the nominal
            # peak voltage for half a cycle (the time scale of T_trip).
            e_threshold_vs=0.10 * v_peak * 0.5 / f_hz,
        )
        values.update(overrides)
        return cls(**values)


@dataclass(frozen=True)
class ZoneSettings:
    """One quadrilateral zone (SPEC §4); impedances in primary Ω on the R–X plane.

    Reactance line through m·Z1 tilted down by `tilt_deg` towards +R;
    right and left blinders parallel to the line angle, crossing the R axis
    at +r_lg_ohm / +r_ll_ohm and −r_left_ohm; forward directional boundary
    dir_min_deg ≤ arg Z ≤ dir_max_deg.
    """

    reach: float
    tilt_deg: float
    r_lg_ohm: float
    r_ll_ohm: float
    r_left_ohm: float
    delay_s: float
    dir_min_deg: float = -15.0  # SPEC §4
    dir_max_deg: float = 115.0  # SPEC §4
    tilt_lg_deg: float | None = None  # the ground loops' own tilt (None: tilt_deg, one line for all six)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        _require(0.0 < self.reach < 1.5, owner, "reach", self.reach, "(0, 1.5) of the line")
        _require(-45.0 <= self.tilt_deg <= 45.0, owner, "tilt_deg", self.tilt_deg, "[-45, 45] degrees")
        if self.tilt_lg_deg is not None:
            _require(-45.0 <= self.tilt_lg_deg <= 45.0, owner, "tilt_lg_deg", self.tilt_lg_deg, "[-45, 45] degrees")
        for name in ("r_lg_ohm", "r_ll_ohm", "r_left_ohm"):
            value = getattr(self, name)
            _require(value > 0.0 and math.isfinite(value), owner, name, value, "> 0")
        _require(self.delay_s >= 0.0 and math.isfinite(self.delay_s), owner, "delay_s", self.delay_s,
                 ">= 0")
        _require(-90.0 <= self.dir_min_deg < self.dir_max_deg <= 180.0, owner, "dir_min_deg/dir_max_deg",
                 (self.dir_min_deg, self.dir_max_deg), "-90 <= dir_min_deg < dir_max_deg <= 180")

    def tilt_for(self, ground_loop: bool) -> float:
        """The reactance line's tilt for a ground (LG) or a phase-to-phase (LL) loop."""
        return self.tilt_lg_deg if (ground_loop and self.tilt_lg_deg is not None) else self.tilt_deg


# Quadrilateral defaults for the SPEC §1 line, set by the usual rules with
# the SG source of SPEC §1, for each loop type from the faults in which it is
# a faulted loop (tests/test_quad.py recomputes each rule: the balanced ones
# from the closed forms, the unbalanced ones from sequence networks solved in
# the tests):
#
# - reactance reach: zone 1 at 0.8, zone 2 at 1.2 of the line (SPEC §4: under-
#   reach by 20 % for CT/VT/line-data errors; over-reach the remote bus by 20 %).
# - tilt (the non-homogeneity / load-flow correction): a loop sees
#   Z = m_f·Z1 + R_f·I_F / I_loop, so a resistive fault moves away from m_f·Z1
#   along arg(I_F / I_loop). Exporting 1 pu, that angle is negative (the remote
#   infeed lags the relay current): an external resistive fault would appear
#   below a flat reactance line (over-reach). Rule: tilt the reactance line
#   down by the most negative arg(I_F / I_loop) of the loop type's own faults
#   at the zone reach with 0 < R_f ≤ 15 Ω (the design fault resistance, the
#   largest of the SPEC fault matrix), rounded up to 0.5°. Zone 2: at the
#   remote bus, the farthest point of this system (the network is not defined
#   beyond it).
#   LL loops (their faults: BC, the BC loop of BCG, ABCG; R_f in each phase):
#   the LL loop's R_f·(I_F1 − I_F2) / (I_1 − I_2) is the balanced fault's
#   R_f·I_F / I_s, the same number for all three: zone 1 −17.19° → 17.5°,
#   zone 2 −20.35° → 20.5°.
#   LG loops: with the phase selection (QuadSettings.phase_selection) a
#   ground loop takes part only in an LG fault (a balanced or a phase-to-
#   phase fault has no residual current, an internal LLG fault has its
#   phase-to-phase loop inside), so their own faults are AG alone: zone 1
#   −11.86° → 12°, zone 2 −15.02° → 15.5° (at R_f → 0), a reactance line of their own
#   (tilt_lg_deg). Without the selection their faults would include both
#   ground loops of a resistive BCG, whose compensated loop current leads its
#   fault current by up to 37.21°, and ABCG (−17.19°): at 37.5° the AG
#   faults near the reach lose their resistive coverage, and at the LL
#   loops' 17.5° the CG loop of BCG and the healthy BG loop of BC (no loop
#   type's own fault) overreach for external faults (9 of 18 each with an SG
#   source). No convex zone avoids that trade: the CG loop of BCG at m_f
#   0.81, 2 Ω (9.7 + j32.4 Ω) lies inside the triangle of the origin, 0.8·Z1
#   and the AG loop of an internal AG fault at 0.75, 5 Ω (12.4 + j31.2 Ω);
#   only the selection, which keeps the ground loops out of LLG faults,
#   separates them (tests/test_quad.py, tests/test_sg_verdicts.py).
# - right blinders: the design fault resistance as the loop sees it at the
#   zone's reach, max R_f·|I_F / I_loop| over R_f ≤ 15 Ω and the loop type's
#   faults, plus 20 % margin, rounded up to 5 Ω. LL loops (BC, BCG and ABCG
#   alike): zone 1 36.0 Ω → 45 Ω; zone 2 (at the remote bus) 52.4 Ω → 65 Ω.
#   LG loops (AG): zone 1 21.4 Ω → 30 Ω, zone 2 32.8 Ω → 40 Ω.
#   Both well inside the load-encroachment limit
#   0.8·R_load = 0.8 × (220 kV)² / 300 MW ≈ 129 Ω.
# - left blinder: no fault resistance moves the impedance left of the line
#   angle; it only has to hold solid faults on the line angle inside with a
#   margin for transient phasor errors: 20 % of the line's X1 (8.7 Ω), rounded
#   up to 9 Ω, more than the whole line's R1 (7.1 Ω). Same for both zones.
# - directional: SPEC §4, −15° … 115°.
# - delays: SPEC §4, 10 ms security time for zone 1, 300 ms for zone 2.
QUAD_ZONE1 = dict(reach=0.8, tilt_deg=17.5, tilt_lg_deg=12.0, r_lg_ohm=30.0, r_ll_ohm=45.0, r_left_ohm=9.0,
                  delay_s=0.010)
QUAD_ZONE2 = dict(reach=1.2, tilt_deg=20.5, tilt_lg_deg=15.5, r_lg_ohm=40.0, r_ll_ohm=65.0, r_left_ohm=9.0,
                  delay_s=0.300)


@dataclass(frozen=True)
class QuadSettings:
    """Phasor-based quadrilateral distance element (SPEC §4), six loops, two zones."""

    r1_ohm: float
    l1_h: float
    r0_ohm: float
    l0_h: float
    fs_hz: float
    i_min_a: float  # loop current supervision: no impedance below this (A RMS)
    zone1: ZoneSettings
    zone2: ZoneSettings
    f_hz: float = 50.0
    cutoff_hz: float = 450.0  # the same anti-aliasing filter as TD21 (SPEC §2)
    # SPEC §4 makes the mimic (DC-offset) filter an option; on by default because
    # without it the decaying DC offset (τ = L1/R1 ≈ 19 ms) makes the full-cycle
    # DFT over-reach transiently: a solid fault at m_f = 0.81 then operates
    # zone 1 despite the 10 ms security time (tests/test_quad.py shows both).
    mimic: bool = True
    # Loop release by fault type (phase selection), as numerical distance relays do it: a ground loop
    # takes part only with residual current, |3I0| ≥ residual_ratio · max |I_phase|, and only the
    # ground loop of the phase that the angle of I2 against I0 selects (the faulted phase of an LG
    # fault, the healthy one of an LLG fault: a ∠(I2a/I0) of 0°, −120°, +120° means A, B, C), and
    # not while that phase's opposite phase-to-phase loop is inside the zone (then it is an LLG
    # fault, which the phase-to-phase loop measures). Without it a phase-to-phase fault's healthy
    # ground loop and an LLG fault's lagging ground loop see the fault short of its place: with an
    # SG source the BC and BCG faults beyond the reach at m_f 0.81–0.99 tripped zone 1 (9 of 18
    # each, tests/test_sg_verdicts.py). residual_ratio 0.1: a CT-accuracy level of false residual
    # (IEC 61869-2 5P: 5 % composite error per phase) stays below it, while over the SPEC matrix an
    # LG or LLG fault's |3I0| is at least 0.9 of its largest phase current with an SG source and 0.4
    # with a GFM (tests/test_quad.py measures it).
    phase_selection: bool = True
    residual_ratio: float = 0.1

    def __post_init__(self) -> None:
        owner = type(self).__name__
        _check_line(owner, self)
        _require(0.0 < self.residual_ratio < 1.0, owner, "residual_ratio", self.residual_ratio, "in (0, 1)")
        self.samples_per_cycle  # noqa: B018 (reading the property validates fs_hz and f_hz)
        _check_lowpass(owner, self.cutoff_hz, self.f_hz, self.fs_hz)
        _require(self.i_min_a > 0.0 and math.isfinite(self.i_min_a), owner, "i_min_a", self.i_min_a, "> 0")
        for name in ("zone1", "zone2"):
            _require(isinstance(getattr(self, name), ZoneSettings), owner, name, getattr(self, name),
                     "a ZoneSettings")

    @cached_property
    def samples_per_cycle(self) -> int:
        return _samples_per_cycle(type(self).__name__, self.fs_hz, self.f_hz)

    @cached_property
    def arm_samples(self) -> int:
        """Samples after reset before the DFT window holds settled data (+1 for the mimic)."""
        return _settle_samples(self.fs_hz) + self.samples_per_cycle + 1

    @cached_property
    def sos(self) -> np.ndarray:
        return _lowpass_sos(self.fs_hz, self.cutoff_hz)

    @property
    def z1_ohm(self) -> complex:
        return complex(self.r1_ohm, 2.0 * math.pi * self.f_hz * self.l1_h)

    @property
    def z0_ohm(self) -> complex:
        return complex(self.r0_ohm, 2.0 * math.pi * self.f_hz * self.l0_h)

    @property
    def k0(self) -> complex:
        """Residual compensation factor (Z0 − Z1) / (3 Z1) of the line (SPEC §4)."""
        return (self.z0_ohm - self.z1_ohm) / (3.0 * self.z1_ohm)

    @classmethod
    def from_line(cls, line: Any, fs_hz: float, *, f_hz: float = 50.0, v_nominal_ll_v: float = 220e3,
                  s_nominal_va: float = 300e6, **overrides: Any) -> "QuadSettings":
        """Defaults of SPEC §4 (the rules above QUAD_ZONE1) for a `LineData`-like line."""
        i_nominal_a = s_nominal_va / (math.sqrt(3.0) * v_nominal_ll_v)
        zone1, zone2 = ZoneSettings(**QUAD_ZONE1), ZoneSettings(**QUAD_ZONE2)
        values: dict[str, Any] = dict(
            r1_ohm=line.r1_ohm, l1_h=line.l1_h, r0_ohm=line.r0_ohm, l0_h=line.l0_h,
            fs_hz=fs_hz, f_hz=f_hz, zone1=zone1, zone2=zone2,
            # 10 % of nominal current: the usual minimum-current supervision of
            # distance loops, below any fault current, above CT noise.
            i_min_a=0.10 * i_nominal_a,
        )
        values.update(overrides)
        return cls(**values)
