"""The quadrilateral's zone shapes for any line (iq_relay/zone_rules.py, scripts/settings --source-z1 ...).

The lab's data give exactly the shipped QUAD_ZONE1/QUAD_ZONE2; another two-source system (132 kV, 60 Hz,
non-homogeneous sources) gives what the rules give when recomputed independently with the test's own
sequence-network solver (tests/_sequence_network.py: Z_loop − m·Z1 from the relay's voltages and currents,
where the module forms I_F / I_loop from the currents); a radial feeder gives its closed forms; the
load-encroachment cap applies and is reported; scripts/settings writes the module's zones into a file that
loads, and refuses bad source data in one line naming the option.
"""

from __future__ import annotations

import cmath
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from _sequence_network import LOOP_NAMES, sequence_fault
from grid_sim.system import DEFAULT_SYSTEM, LineData, TestSystem
from iq_relay.core._settings import QUAD_ZONE1, QUAD_ZONE2
from iq_relay.settings_file import (DEFAULT_RELAYS_FILE, RF_DESIGN_DEFAULT, ZONE_SHAPES, load_relays,
                                    main as settings_main)
from iq_relay.zone_rules import (LAB_Z1_OHM, RF_DESIGN_OHM, SHAPE_NAMES, ZoneRuleError, ohm_step_scale,
                                 zone_rules)

ROOT = Path(__file__).resolve().parents[1]
S = DEFAULT_SYSTEM
LOOP_INDEX = {name: k for k, name in enumerate(LOOP_NAMES)}
OWN_FAULTS = {"LL": (("ABCG", "BC"), ("BC", "BC"), ("BCG", "BC")), "LG": (("AG", "AG"),)}  # as tests/test_quad.py


def round_up(x: float, step: float) -> float:
    return math.ceil(x / step - 1e-9) * step


def lab_rules():
    """The lab's system as the relay sees it (tests/_sequence_network.py's networks): the source behind the
    relay is Zs plus the Δ/Y0 leakage in the positive sequence, the leakage alone in the zero sequence."""
    return zone_rules(S.z_line1_ohm, S.z_line0_ohm, zs1_ohm=S.z_source_ohm + S.z_transformer_ohm,
                      zs0_ohm=S.z_transformer_ohm, zr1_ohm=S.z_grid_ohm, zr0_ohm=S.z_grid0_ohm,
                      export_pu=S.p_prefault_pu, rf_design_ohm=15.0, v_nominal_ll_v=S.v_base_ll_v,
                      s_nominal_va=S.s_base_va)


def reference(system: TestSystem, m_rule: float, rf_design: float) -> dict[str, tuple[float, float]]:
    """(most negative arg(I_F/I_loop) in degrees, max R_f·|I_F/I_loop|) per loop type, over the grid of
    tests/test_quad.py scaled to rf_design, from the sequence networks' loop impedances."""
    r_f = np.r_[1e-3, np.linspace(rf_design / 60.0, rf_design, 60)]
    out = {}
    for loop_type, faults in OWN_FAULTS.items():
        terms = [np.array([sequence_fault(system, f, m_rule, r).apparent_impedance_ohm[LOOP_INDEX[loop]]
                           for r in r_f]) - m_rule * system.z_line1_ohm for f, loop in faults]
        out[loop_type] = (min(np.degrees(np.angle(t / r_f)).min() for t in terms),
                          max(np.abs(t).max() for t in terms))
    return out


# --- the lab ----------------------------------------------------------------------------------------------------

def test_the_lab_data_give_exactly_the_shipped_zones() -> None:
    rules = lab_rules()
    for zone, shipped in (("zone1", QUAD_ZONE1), ("zone2", QUAD_ZONE2)):
        assert getattr(rules, zone).settings() == {name: shipped[name] for name in SHAPE_NAMES}, zone
    assert (rules.right_step_ohm, rules.left_step_ohm, rules.angle_step_deg) == (5.0, 1.0, 0.5)
    assert not rules.capped and rules.load_limit_ohm == pytest.approx(0.8 * 220e3**2 / 300e6)
    # The raw figures, as tests/test_quad.py's own_rule finds them (its grid starts at R_f = 1 mΩ; the module
    # samples R_f → 0 closer, which is where these extremes lie): the comment above QUAD_ZONE1 quotes
    # -17.19°, -20.35°, 36.0, 52.4, 21.4 and 32.8 Ω, and X1 8.7 Ω.
    for zone, m_rule in (("zone1", 0.8), ("zone2", 1.0)):
        z, ref = getattr(rules, zone), reference(S, m_rule, 15.0)
        assert z.rule_point == m_rule
        assert z.arg_ll_deg == pytest.approx(ref["LL"][0], abs=1e-3)
        assert z.arg_lg_deg == pytest.approx(ref["LG"][0], abs=1e-3)
        assert z.seen_ll_ohm == pytest.approx(ref["LL"][1], rel=1e-9)
        assert z.seen_lg_ohm == pytest.approx(ref["LG"][1], rel=1e-9)
    assert (round(rules.zone1.arg_ll_deg, 2), round(rules.zone2.arg_ll_deg, 2)) == (-17.19, -20.35)
    assert (round(rules.zone1.seen_ll_ohm, 1), round(rules.zone2.seen_ll_ohm, 1),
            round(rules.zone1.seen_lg_ohm, 1), round(rules.zone2.seen_lg_ohm, 1)) == (36.0, 52.4, 21.4, 32.8)
    assert round(rules.zone1.left_ohm, 1) == 8.7


def test_the_ohm_steps_scale_with_the_line_and_are_the_labs_for_the_lab() -> None:
    assert abs(LAB_Z1_OHM) == pytest.approx(abs(S.z_line1_ohm))
    assert ohm_step_scale(S.z_line1_ohm) == 1.0
    # The 1-2-5 number nearest |Z1| / 44.06 Ω on a log scale: a 2 km 4.16 kV feeder (0.867 Ω) 0.02, a 45 km
    # 132 kV line (18.4 Ω) 0.5, a 300 km 400 kV line (~95 Ω) 2.
    assert ohm_step_scale(complex(0.380403, 0.779324)) == 0.02
    assert ohm_step_scale(45 * complex(0.12, 0.39)) == 0.5
    assert ohm_step_scale(300 * complex(0.03, 0.32)) == 2.0
    assert RF_DESIGN_DEFAULT == RF_DESIGN_OHM == 15.0 and ZONE_SHAPES == SHAPE_NAMES


# --- another two-source system, against the independent reference -------------------------------------------

W60 = 2.0 * math.pi * 60.0


@dataclass(frozen=True)
class OtherSystem(TestSystem):
    """A 132 kV, 60 Hz system with sources of their own angles (not the lab's homogeneous SIR 0.3)."""

    __test__ = False
    zs: complex = 1.8 + 14.0j  # sending source, referred to the line side, before its transformer
    zg: complex = 4.5 + 21.0j  # remote source
    zg0: complex = 9.0 + 50.0j

    @property
    def z_source_ohm(self) -> complex:
        return self.zs

    @property
    def z_grid_ohm(self) -> complex:
        return self.zg

    @property
    def z_grid0_ohm(self) -> complex:
        return self.zg0


OTHER = OtherSystem(f_hz=60.0, s_base_va=150e6, v_base_ll_v=132e3, transformer_leakage_pu=0.08, p_prefault_pu=0.7,
                    line=LineData(r1_ohm_per_km=0.12, l1_h_per_km=0.39 / W60, c1_f_per_km=0.0, r0_ohm_per_km=0.36,
                                  l0_h_per_km=1.21 / W60, c0_f_per_km=0.0, length_km=45.0))
OTHER_ZS1 = OTHER.z_source_ohm + OTHER.z_transformer_ohm  # 1.8+j23.29 Ω at the relay bus
OTHER_ZS0 = OTHER.z_transformer_ohm  # j9.29 Ω: the Δ/Y0 transformer's leakage
OTHER_RF = 10.0


def other_rules(**changes):
    args = dict(zs1_ohm=OTHER_ZS1, zs0_ohm=OTHER_ZS0, zr1_ohm=OTHER.zg, zr0_ohm=OTHER.zg0, export_pu=0.7,
                rf_design_ohm=OTHER_RF, v_nominal_ll_v=132e3, s_nominal_va=150e6)
    args.update(changes)
    return zone_rules(OTHER.z_line1_ohm, OTHER.z_line0_ohm, **args)


def test_another_two_source_system_gives_what_the_independent_sequence_networks_give() -> None:
    rules = other_rules()
    # |Z1| = 18.4 Ω: the lab's steps × 0.5 (tests above), 2.5 Ω and 0.5 Ω.
    assert (rules.right_step_ohm, rules.left_step_ohm) == (2.5, 0.5)
    for zone, m_rule in (("zone1", 0.8), ("zone2", 1.0)):
        z, ref = getattr(rules, zone), reference(OTHER, m_rule, OTHER_RF)
        assert z.arg_ll_deg == pytest.approx(ref["LL"][0], abs=1e-3) and z.arg_ll_deg < -5.0
        assert z.arg_lg_deg == pytest.approx(ref["LG"][0], abs=1e-3) and z.arg_lg_deg < -5.0
        assert z.seen_ll_ohm == pytest.approx(ref["LL"][1], rel=1e-9)
        assert z.seen_lg_ohm == pytest.approx(ref["LG"][1], rel=1e-9)
        assert z.settings() == {
            "tilt_deg": round_up(-ref["LL"][0], 0.5), "tilt_lg_deg": round_up(-ref["LG"][0], 0.5),
            "r_ll_ohm": round_up(1.2 * ref["LL"][1], 2.5), "r_lg_ohm": round_up(1.2 * ref["LG"][1], 2.5),
            "r_left_ohm": round_up(0.2 * OTHER.z_line1_ohm.imag, 0.5)}, zone
    # The figures (steady state, R_f 10 Ω, exporting 0.7 pu of 150 MVA).
    assert rules.zone1.settings() == dict(tilt_deg=11.5, tilt_lg_deg=9.5, r_ll_ohm=27.5, r_lg_ohm=15.0, r_left_ohm=4.0)
    assert rules.zone2.settings() == dict(tilt_deg=13.5, tilt_lg_deg=11.5, r_ll_ohm=30.0, r_lg_ohm=17.5, r_left_ohm=4.0)
    assert not rules.capped


def test_importing_the_ratio_turns_up_and_the_line_stays_flat() -> None:
    """Importing, the remote infeed leads: no fault turns below the R axis, and the rule never tilts up."""
    rules = other_rules(export_pu=-0.7)
    for zone, m_rule in (("zone1", 0.8), ("zone2", 1.0)):
        z = getattr(rules, zone)
        assert z.arg_ll_deg == pytest.approx(importing_ll_arg(m_rule), abs=1e-3) and z.arg_ll_deg > 0.0
        assert z.tilt_deg == 0.0


def importing_ll_arg(m_rule: float) -> float:
    """The LL loops' most negative arg(I_F/I_loop) importing 0.7 pu: the balanced fault's closed form
    I_F / I_s with the remote infeed. (_sequence_network.prefault_state solves the load angle in [0°, 89°],
    exporting; importing needs a negative one, so the load flow is solved here, the same way.)"""
    z_path = OTHER.z_grid_ohm + OTHER.z_line1_ohm
    v = OTHER.v_base_phase_v

    def p(delta: float) -> float:
        i = (cmath.rect(v, delta) - v) / z_path
        return 3.0 * (cmath.rect(v, delta) * i.conjugate()).real + 0.7 * OTHER.s_base_va

    delta = brentq(p, -math.radians(89.0), 0.0, xtol=1e-15)
    v1, i1 = cmath.rect(v, delta), (cmath.rect(v, delta) - v) / z_path
    r_f = np.r_[1e-3, np.linspace(OTHER_RF / 60.0, OTHER_RF, 60)]
    zl = OTHER.z_line1_ohm
    local, remote = OTHER_ZS1 + m_rule * zl, OTHER.zg + (1.0 - m_rule) * zl
    i_f = (v1 - m_rule * zl * i1) / (local * remote / (local + remote) + r_f)
    i_s = i1 + i_f * remote / (local + remote)
    return float(np.degrees(np.angle(i_f / i_s)).min())


# --- a radial feeder ----------------------------------------------------------------------------------------------

MILE = 1.609344
FEEDER_Z1 = complex(0.3061, 0.6271) / MILE * 2.0  # 2 km of the IEEE 123-bus configuration 1 (feeder_relays.yaml)
FEEDER_Z0 = complex(0.7736, 1.9372) / MILE * 2.0
FEEDER_SOURCE = dict(zs1_ohm=0.05 + 0.5j, zs0_ohm=0.4j)  # a 4.16 kV substation, Δ/Y0 transformer


def test_a_radial_feeder_has_no_infeed_the_ll_loops_see_r_f_itself() -> None:
    rules = zone_rules(FEEDER_Z1, FEEDER_Z0, **FEEDER_SOURCE, rf_design_ohm=1.5, v_nominal_ll_v=4160.0,
                       s_nominal_va=5e6)
    assert rules.radial and rules.export_pu is None
    assert (rules.right_step_ohm, rules.left_step_ohm) == (0.1, 0.02)  # the lab's × 0.02 (|Z1| 0.867 Ω)
    k0 = (FEEDER_Z0 - FEEDER_Z1) / (3.0 * FEEDER_Z1)
    for z in (rules.zone1, rules.zone2):
        # LL loops: I_F = I_loop, all the fault current comes through the relay: no tilt, R_f as it is.
        assert z.tilt_deg == 0.0 and z.arg_ll_deg == pytest.approx(0.0, abs=1e-9)
        assert z.seen_ll_ohm == pytest.approx(1.5) and z.r_ll_ohm == round_up(1.2 * 1.5, 0.1) == 1.8
        # LG loops: I_loop = I_a (1 + k0) with I_a = I_F, so the fault resistance is seen as R_f / (1 + k0).
        # This feeder's Z0 is more inductive than its Z1: arg(1 + k0) = +2.55°, and the rule tilts the ground
        # loops' line down by it (no infeed: the compensation's own angle).
        assert z.arg_lg_deg == pytest.approx(-math.degrees(cmath.phase(1.0 + k0)), abs=1e-6)
        assert z.tilt_lg_deg == round_up(math.degrees(cmath.phase(1.0 + k0)), 0.5) == 3.0
        assert z.seen_lg_ohm == pytest.approx(1.5 / abs(1.0 + k0))
        assert z.r_lg_ohm == round_up(1.2 * 1.5 / abs(1.0 + k0), 0.1) == 1.1
        # Left blinder: 20 % of X1 = 0.156 Ω on 0.02 Ω steps, not the lab's 1 Ω.
        assert z.r_left_ohm == round_up(0.2 * FEEDER_Z1.imag, 0.02) == 0.16
    assert not rules.capped


def test_a_radial_line_whose_z0_is_less_inductive_than_z1_needs_no_tilt_at_all() -> None:
    # The lab's line (arg Z0 77.0° < arg Z1 80.7°) fed radially: arg(1 + k0) < 0, the ratio turns up, flat.
    rules = zone_rules(S.z_line1_ohm, S.z_line0_ohm, zs1_ohm=S.z_source_ohm + S.z_transformer_ohm,
                       zs0_ohm=S.z_transformer_ohm, v_nominal_ll_v=220e3, s_nominal_va=300e6)
    k0 = (S.z_line0_ohm - S.z_line1_ohm) / (3.0 * S.z_line1_ohm)
    assert cmath.phase(1.0 + k0) < 0.0
    for z in (rules.zone1, rules.zone2):
        assert (z.tilt_deg, z.tilt_lg_deg) == (0.0, 0.0)
        assert z.r_ll_ohm == round_up(1.2 * 15.0, 5.0) == 20.0
        assert z.r_lg_ohm == round_up(1.2 * 15.0 / abs(1.0 + k0), 5.0) == 15.0


def test_the_load_encroachment_limit_caps_the_blinders_and_says_so() -> None:
    # The feeder with the lab's 15 Ω: R_f as the loops see it (18 Ω with the margin) is far beyond the
    # load impedance's 0.8·V²/S = 2.77 Ω; the blinders stop there, on the step below it.
    rules = zone_rules(FEEDER_Z1, FEEDER_Z0, **FEEDER_SOURCE, rf_design_ohm=15.0, v_nominal_ll_v=4160.0,
                       s_nominal_va=5e6)
    assert rules.load_limit_ohm == pytest.approx(0.8 * 4160.0**2 / 5e6)
    assert rules.capped == [("zone1.r_ll_ohm", 18.0, 2.7), ("zone1.r_lg_ohm", 10.9, 2.7),
                            ("zone2.r_ll_ohm", 18.0, 2.7), ("zone2.r_lg_ohm", 10.9, 2.7)]
    assert rules.zone1.r_ll_ohm == rules.zone1.r_lg_ohm == 2.7 < rules.load_limit_ohm
    assert rules.zone1.r_left_ohm == 0.16 and not [c for c in rules.capped if "left" in c[0]]


@pytest.mark.parametrize("change, parameter", [
    (dict(zs1_ohm=-0.1 + 1j), "zs1_ohm"), (dict(zs0_ohm=0.1 - 1j), "zs0_ohm"),
    (dict(rf_design_ohm=0.0), "rf_design_ohm"),
    (dict(rf_design_ohm=float("nan")), "rf_design_ohm"), (dict(zr1_ohm=1 + 5j), "zr0_ohm"),
    (dict(zr1_ohm=1 + 5j, zr0_ohm=3 + 15j, export_pu=50.0), "export_pu"), (dict(zone1_point=1.0), "zone1_point"),
])
def test_the_module_refuses_data_it_cannot_use(change, parameter: str) -> None:
    args = dict(FEEDER_SOURCE, v_nominal_ll_v=4160.0, s_nominal_va=5e6)
    args.update(change)
    with pytest.raises(ZoneRuleError) as exc:
        zone_rules(FEEDER_Z1, FEEDER_Z0, **args)
    assert exc.value.parameter == parameter and "\n" not in str(exc.value)


# --- scripts/settings ---------------------------------------------------------------------------------------------

def _c(z: complex) -> str:
    return f"{z.real!r}+j{z.imag!r}"


OTHER_ARGS = ["--line-z1", "0.12+j0.39", "--line-z0", "0.36+j1.21", "--per", "km", "--length", "45", "--f", "60",
              "--v-nominal-kv", "132", "--s-nominal-mva", "150", "--source-z1", _c(OTHER_ZS1),
              "--source-z0", _c(OTHER_ZS0), "--remote-z1", _c(OTHER.zg), "--remote-z0", _c(OTHER.zg0),
              "--export-pu", "0.7", "--rf-design", "10"]


def _quad_zones(path: Path) -> dict[str, float]:
    (quad,) = [r for r in load_relays(path) if r.kind == "quad"]
    return {k: v for k, v in quad.params.items() if k.split(".")[-1] in SHAPE_NAMES}


def test_scripts_settings_with_source_data_writes_the_modules_zones(tmp_path: Path) -> None:
    out = tmp_path / "line.yaml"
    done = subprocess.run([str(ROOT / "scripts" / "settings"), *OTHER_ARGS, "--out", str(out)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _quad_zones(out) == other_rules().values()
    text = out.read_text()
    header = [line for line in text.splitlines() if line.startswith("#")]
    assert any("Zone shapes (tilts, right and left blinders): iq_relay/zone_rules.py" in h and "R_f,design = 10 Ω" in h
               and "exporting 0.7 pu (105 MW)" in h for h in header)
    assert any(h.startswith("# zone1, faults at m = 0.8 (its reach):") and "-11.31° -> tilt_deg 11.5" in h
               and "21.45 Ω (+20 %: 25.73) -> r_ll_ohm 27.5" in h for h in header)
    assert any(h.startswith("# zone2, faults at m = 1 (the remote bus):") for h in header)
    assert "# Load encroachment: blinders inside 0.8·V²/S = 92.93 Ω; no blinder capped." in header
    assert not any("are the lab line's" in h for h in header)


def test_an_explicit_set_wins_over_the_rules_and_zone1s_reach_is_its_rule_point(tmp_path: Path) -> None:
    assert settings_main([*OTHER_ARGS, "--set", "zone1.r_ll_ohm=30.0", "--set", "zone1.reach=0.85",
                          "--out", str(tmp_path / "x.yaml")]) == 0
    want = other_rules(zone1_point=0.85).values()
    assert want["zone1.tilt_deg"] != other_rules().values()["zone1.tilt_deg"]  # the rule point moved the tilt
    assert _quad_zones(tmp_path / "x.yaml") == {**want, "zone1.r_ll_ohm": 30.0}


def test_a_radial_feeder_with_a_large_design_resistance_reports_the_cap_in_the_header(tmp_path: Path) -> None:
    out = tmp_path / "feeder.yaml"
    assert settings_main(["--line-z1", "0.3061+j0.6271", "--line-z0", "0.7736+j1.9372", "--per", "mile", "--length",
                          "2", "--f", "60", "--v-nominal-kv", "4.16", "--s-nominal-mva", "5", "--source-z1",
                          "0.05+j0.5", "--source-z0", "0+j0.4", "--out", str(out)]) == 0
    text = out.read_text()
    assert "no remote source (radial: set at no load, no infeed); R_f,design = 15 Ω (the default, the lab's)" in text
    assert ("CAPPED there: zone1.r_ll_ohm 18 -> 2.7 Ω, zone1.r_lg_ohm 10.9 -> 2.7 Ω, zone2.r_ll_ohm 18 -> 2.7 Ω, "
            "zone2.r_lg_ohm 10.9 -> 2.7 Ω.") in text
    assert _quad_zones(out)["zone1.r_ll_ohm"] == 2.7 and _quad_zones(out)["zone1.tilt_deg"] == 0.0


def test_without_source_data_the_header_says_the_zone_shapes_are_the_lab_lines(tmp_path: Path) -> None:
    line = ["--line-z1", "0.12+j0.39", "--line-z0", "0.36+j1.21", "--per", "km", "--length", "45", "--f", "60"]
    assert settings_main([*line, "--out", str(tmp_path / "a.yaml")]) == 0
    assert ("# The quadrilateral's zone shapes (tilts, right and left blinders) are the lab line's (QUAD_ZONE1/"
            "QUAD_ZONE2 of iq_relay/core/_settings.py), not derived for this line: review them") in (
        tmp_path / "a.yaml").read_text()
    assert _quad_zones(tmp_path / "a.yaml") == {f"{z}.{k}": float(v) for z, d in (("zone1", QUAD_ZONE1),
                                                ("zone2", QUAD_ZONE2)) for k, v in d.items() if k in SHAPE_NAMES}
    assert settings_main([*line, "--set", "zone1.tilt_deg=3", "--out", str(tmp_path / "b.yaml")]) == 0
    text = (tmp_path / "b.yaml").read_text()
    assert "# The zone shapes not set by --set (zone1.tilt_lg_deg, zone1.r_ll_ohm, " in text


def test_the_lab_file_is_still_byte_for_byte_what_scripts_settings_lab_writes(tmp_path: Path) -> None:
    """tests/test_settings_file.py compares the parsed documents; the bytes too, with the file's own notes."""
    shipped = DEFAULT_RELAYS_FILE.read_text()
    notes = [line[2:] for line in shipped.splitlines()[:3]]
    out = tmp_path / "lab.yaml"
    assert settings_main(["--lab", *[a for n in notes for a in ("--note", n)], "--out", str(out)]) == 0
    rel = "ros_ws/src/iq_relay/config/lab_relays.yaml"
    assert out.read_text().replace(f"--lab --out {out}", f"--lab --out {rel}") == shipped


LAB_LINE_ARGS = ["--line-z1", "1+j5", "--line-z0", "3+j15", "--length", "10", "--f", "50"]
SRC = ["--source-z1", "0.1+j2", "--source-z0", "0+j1"]


@pytest.mark.parametrize("argv, message", [
    ([*LAB_LINE_ARGS, "--source-z1=-1+j5", "--source-z0", "0+j1"], "--source-z1 '-1+j5': R must be >= 0"),
    ([*LAB_LINE_ARGS, "--source-z1", "1+j5", "--source-z0=-0.5+j1"], "--source-z0 '-0.5+j1': R must be >= 0"),
    ([*LAB_LINE_ARGS, *SRC, "--remote-z1=-1+j5", "--remote-z0", "1+j5"], "--remote-z1 '-1+j5': R must be >= 0"),
    ([*LAB_LINE_ARGS, *SRC, "--rf-design", "0"], "--rf-design 0 is out of range; allowed: (0, 10000]"),
    ([*LAB_LINE_ARGS, *SRC, "--rf-design", "nan"], "--rf-design nan is out of range; allowed: (0, 10000]"),
    ([*LAB_LINE_ARGS, *SRC, "--rf-design", "-2"], "--rf-design -2 is out of range"),
    ([*LAB_LINE_ARGS, *SRC, "--rf-design", "many"], "--rf-design 'many': expected a number"),
    ([*LAB_LINE_ARGS, *SRC, "--remote-z1", "1+j5"], "--remote-z1 without --remote-z0"),
    ([*LAB_LINE_ARGS, *SRC, "--remote-z0", "1+j5"], "--remote-z0 without --remote-z1"),
    ([*LAB_LINE_ARGS, "--source-z1", "1+j5"], "--source-z1 without --source-z0"),
    ([*LAB_LINE_ARGS, "--remote-z1", "1+j5", "--remote-z0", "1+j5"], "--remote-z1 is for the zone rules: it needs"),
    ([*LAB_LINE_ARGS, "--rf-design", "5"], "--rf-design is for the zone rules: it needs --source-z1"),
    ([*LAB_LINE_ARGS, *SRC, "--export-pu", "0.5"], "--export-pu needs a remote source"),
    ([*LAB_LINE_ARGS, *SRC, "--remote-z1", "1+j5", "--remote-z0", "3+j15", "--export-pu", "inf"],
     "--export-pu inf is out of range; allowed: [-10, 10]"),
    ([*LAB_LINE_ARGS, *SRC, "--remote-z1", "10+j50", "--remote-z0", "30+j150", "--export-pu", "9"],
     "--export-pu: no pre-fault load flow carries 2700 MW"),
    ([*LAB_LINE_ARGS, *SRC, "--set", "zone1.reach=1.2"], "--set zone1.reach=1.2: the zone rules set zone 1 from"),
])
def test_scripts_settings_refuses_bad_source_data_in_one_line(tmp_path: Path, capsys, argv: list[str],
                                                              message: str) -> None:
    assert settings_main([*argv, "--out", str(tmp_path / "r.yaml")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and err.startswith("settings: error: "), err
    assert not (tmp_path / "r.yaml").exists()


def test_the_script_exits_2_with_one_line(tmp_path: Path) -> None:
    done = subprocess.run([str(ROOT / "scripts" / "settings"), *LAB_LINE_ARGS, *SRC, "--rf-design", "nan",
                           "--out", str(tmp_path / "r.yaml")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.splitlines() == [
        "settings: error: --rf-design nan is out of range; allowed: (0, 10000] (ohms per faulted phase)"]
