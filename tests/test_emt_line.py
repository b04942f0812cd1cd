"""Line model: modal Bergeron with lumped losses, and the choice of section model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grid_sim.emt import Scenario, ScenarioError, simulate
from grid_sim.emt._line import (BergeronSection, LumpedSection, bergeron_history, bergeron_store,
                                line_section)
from grid_sim.system import DEFAULT_SYSTEM, LineData, operating_point

LINE = DEFAULT_SYSTEM.line
DT = 10e-6
MODES = {"zero": 0, "aerial": 1}


def _drive(sec: BergeronSection, mode: int, n_steps: int, source, r_source: float, z_load: float | None):
    """One mode of a section: a voltage source behind r_source at end 0, end 1 open or resistive."""
    nb = sec.buffer_len
    buf = np.zeros((2, 3, nb))
    zinv, h = 1.0 / sec.z_ohm[mode], sec.h[mode]
    d, fr = int(sec.delay_steps[mode]), float(sec.delay_frac[mode])
    v = np.zeros((n_steps, 2))
    i = np.zeros((n_steps, 2))
    for c in range(n_steps):
        i_hist = [bergeron_history(buf, c, nb, end, mode, d, fr, h) for end in (0, 1)]
        v0 = (source(c * DT) / r_source - i_hist[0]) / (1.0 / r_source + zinv)
        g_load = 0.0 if z_load is None else 1.0 / z_load
        v1 = -i_hist[1] / (zinv + g_load)
        for end, vv in enumerate((v0, v1)):
            i[c, end] = vv * zinv + i_hist[end]
            v[c, end] = vv
            bergeron_store(buf, c, nb, end, mode, vv, i[c, end], zinv, h)
    return v, i


@pytest.mark.parametrize("mode_name", list(MODES))
def test_energised_open_line_wave_arrives_after_travel_time(mode_name: str) -> None:
    mode = MODES[mode_name]
    sec = line_section(LINE, LINE.length_km, DT, 2500.0)
    assert isinstance(sec, BergeronSection)
    tau = float(sec.tau_s[mode])
    v, _ = _drive(sec, mode, int(3 * tau / DT), lambda t: 1.0, 1e-3, None)
    arrived = np.flatnonzero(np.abs(v[:, 1]) > 1e-6)[0] * DT
    print(f"{mode_name}: τ = {tau * 1e6:.2f} µs (l·√(LC)), first far-end response at {arrived * 1e6:.2f} µs")
    assert abs(arrived - tau) <= DT
    # Open end doubles the incident wave (less the series loss, ≈ e^(−R/2Zc)).
    peak = v[: int(2.5 * tau / DT), 1].max()
    assert peak == pytest.approx(2.0 * math.exp(-float(sec.r_ohm[mode]) / (2.0 * float(sec.zc_ohm[mode]))), rel=0.01)


@pytest.mark.parametrize("mode_name", list(MODES))
def test_steady_state_currents_match_hyperbolic_solution(mode_name: str) -> None:
    mode = MODES[mode_name]
    sec = line_section(LINE, LINE.length_km, DT, 2500.0)
    w, z_load, r_source = 2 * math.pi * 50.0, 300.0, 5.0
    n = int(0.6 / DT)
    v, i = _drive(sec, mode, n, lambda t: math.sqrt(2.0) * math.cos(w * t), r_source, z_load)
    # Exact two-port of the same mode (hyperbolic functions of γℓ).
    r, l, c = ((LINE.r0_ohm_per_km, LINE.l0_h_per_km, LINE.c0_f_per_km) if mode == 0 else
               (LINE.r1_ohm_per_km, LINE.l1_h_per_km, LINE.c1_f_per_km))
    z, y = complex(r, w * l), complex(0.0, w * c)
    gl, zc = np.sqrt(z * y) * LINE.length_km, np.sqrt(z / y)
    a, b, cc = np.cosh(gl), zc * np.sinh(gl), np.sinh(gl) / zc
    v2 = 1.0 / (a + b / z_load + r_source * (cc + a / z_load))  # source 1 V RMS behind r_source
    i2 = v2 / z_load
    i1 = cc * v2 + a * i2
    t = np.arange(n) * DT
    last = slice(n - int(0.02 / DT), n)
    for got, want, name in ((i[:, 0], i1, "sending"), (-i[:, 1], i2, "receiving")):
        ph = math.sqrt(2.0) / (last.stop - last.start) * np.sum(got[last] * np.exp(-1j * w * t[last]))
        err = abs(ph / want - 1.0)
        print(f"{mode_name} {name}-end current: |error| {100 * err:.4f} %")
        assert err < 0.005


def test_network_steady_state_matches_load_flow() -> None:
    """The whole SG network: relay current at bus 1 against the exact (hyperbolic) load flow."""
    rec = simulate(Scenario(source="SG", fault_type="none", duration_s=0.1))
    op = operating_point(DEFAULT_SYSTEM)
    w = DEFAULT_SYSTEM.omega
    last = rec.t_s >= rec.t_s[-1] - 0.02 + 1e-9
    for p, shift in enumerate(np.exp(-2j * np.pi / 3 * np.arange(3))):
        ph = math.sqrt(2.0) / last.sum() * np.sum(rec.i[last, p] * np.exp(-1j * w * rec.t_s[last]))
        assert abs(ph / (op.i_bus1 * shift) - 1.0) < 0.005


def test_section_model_choice_and_errors() -> None:
    assert isinstance(line_section(LINE, 50.0, DT, 2500.0), BergeronSection)
    # 1 km: 3.4 µs < 10 µs, electrically short → one pi section.
    assert isinstance(line_section(LINE, 1.0, DT, 2500.0), LumpedSection)
    # Without capacitance a line is exactly a series R-L, whatever its length.
    assert isinstance(line_section(LINE.without_shunt(), 80.0, DT, 2500.0), LumpedSection)
    with pytest.raises(ScenarioError, match="cannot resolve the 5 km line section"):
        line_section(LINE, 5.0, 40e-6, 2500.0)
    with pytest.raises(ScenarioError, match="zero in both sequences"):
        line_section(LineData(c0_f_per_km=0.0), 50.0, DT, 2500.0)
