"""SPEC §5 validation case: the EMT steady state against the closed forms of iq_relay.core.iq_network.

Strong SG; at inception its impedance steps ×5 and its EMF to 0.33 pu; 10 Ω balanced fault at
m_f = 0.2. The closed forms (written by the relay-cores issue, not here) neglect the line's
capacitance: without it in the simulation they must agree within 0.5 % and 0.5°; with it, within
2 % and 2° for Δv_s and ψ_op. Δi_s is the exception: the fault changes the line's charging
current by ≈ 3 % of Δi_s (the 10 Ω fault at 0.2 collapses the voltage along the line), so the
capacitance-free closed form is 3.1 % off the exact distributed-line answer, and a correct EMT
must be too. There the simulation is held to that exact answer (hyperbolic two-ports, solved
here) within 0.5 %, and the closed form's gap to it must be the capacitance's (> 2 %).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from grid_sim.emt import Scenario, SourceStep, simulate
from grid_sim.system import DEFAULT_SYSTEM, TestSystem, operating_point
from iq_relay.core import iq_network

M_F, R_F, REACH = 0.2, 10.0, 0.8
STEP = SourceStep(z_factor=5.0, emf_pu=0.33)


def _phasor(x: np.ndarray, t_s: np.ndarray, start_s: float, f_hz: float) -> complex:
    """Full-cycle DFT phasor (RMS) of the cycle starting at start_s, referred to t = 0."""
    n = int(round(1.0 / (f_hz * (t_s[1] - t_s[0]))))
    k = int(np.searchsorted(t_s, start_s - 1e-12))
    w = slice(k, k + n)
    return complex(math.sqrt(2.0) / n * np.sum(x[w] * np.exp(-2j * math.pi * f_hz * t_s[w])))


def _closed_form(system):
    op = operating_point(system.without_shunt())
    e_fault = cmath.rect(STEP.emf_pu * system.v_base_phase_v, cmath.phase(op.e_source))
    return iq_network(system, m_f=M_F, r_f_ohm=R_F, dz_s_ohm=(STEP.z_factor - 1.0) * system.z_source_ohm,
                      de_s_v=op.e_source - e_fault, reach=REACH)


def _simulated(system):
    rec = simulate(Scenario(source="SG", fault_type="ABCG", m_f=M_F, r_f_ohm=R_F, prefault_s=0.1,
                            duration_s=0.5, source_step=STEP, system=system))
    f = system.f_hz
    t_pre = rec.fault_inception_s - 2.0 / f  # the relay's memory, p = 2 cycles back
    t_late = rec.fault_inception_s + 0.3  # 15 time constants L/R: the DC offset is gone
    t_late -= (t_late - t_pre) % (1.0 / f) - 1.0 / f  # whole cycles after t_pre, as v(t) − v(t − pT)
    di = _phasor(rec.i[:, 0], rec.t_s, t_late, f) - _phasor(rec.i[:, 0], rec.t_s, t_pre, f)
    dv = _phasor(rec.v[:, 0], rec.t_s, t_late, f) - _phasor(rec.v[:, 0], rec.t_s, t_pre, f)
    psi = abs(dv - REACH * system.z_line1_ohm * di)
    return di, dv, psi


def _errors(sim: complex, ref: complex) -> tuple[float, float]:
    return abs(abs(sim) / abs(ref) - 1.0) * 100.0, abs(math.degrees(cmath.phase(sim / ref)))


def _exact_delta_i(system: TestSystem) -> complex:
    """Fault-state relay current increment with the exact distributed line (nodal, 3 nodes)."""
    op = operating_point(system)

    def y_two_port(fraction: float) -> np.ndarray:
        a, b, _, d = system.line.abcd(system.f_hz, fraction)
        return np.array([[d / b, -1.0 / b], [-1.0 / b, a / b]])

    zs = STEP.z_factor * system.z_source_ohm + system.z_transformer_ohm
    e_fault = cmath.rect(STEP.emf_pu * system.v_base_phase_v, cmath.phase(op.e_source))
    y = np.zeros((3, 3), complex)
    j = np.array([e_fault / zs, 0.0, op.e_grid / system.z_grid_ohm])
    y[0, 0] += 1.0 / zs
    y[0:2, 0:2] += y_two_port(M_F)
    y[1:3, 1:3] += y_two_port(1.0 - M_F)
    y[1, 1] += 1.0 / R_F
    y[2, 2] += 1.0 / system.z_grid_ohm
    v = np.linalg.solve(y, j)
    return (e_fault - v[0]) / zs - op.i_bus1


@pytest.mark.parametrize("with_shunt, tol_pct, tol_deg", [(True, 2.0, 2.0), (False, 0.5, 0.5)])
def test_steady_state_matches_closed_forms(with_shunt: bool, tol_pct: float, tol_deg: float) -> None:
    system = DEFAULT_SYSTEM if with_shunt else DEFAULT_SYSTEM.without_shunt()
    ref = _closed_form(system)
    di, dv, psi = _simulated(system)
    checks = [("Δv_s", dv, complex(ref.delta_v_s), tol_pct, tol_deg)]
    if with_shunt:
        exact = _exact_delta_i(system)
        gap_pct, _ = _errors(complex(ref.delta_i_s), exact)
        print(f"closed-form Δi_s vs exact distributed line: {gap_pct:.2f} %")
        assert gap_pct > 2.0  # the capacitance's share; if this fails, restore the 2 % check below
        checks.append(("Δi_s vs exact", di, exact, 0.5, 0.5))
    else:
        checks.append(("Δi_s", di, complex(ref.delta_i_s), tol_pct, tol_deg))
    for name, sim, want, tp, td in checks:
        err_pct, err_deg = _errors(sim, want)
        print(f"{name}: {err_pct:.3f} % {err_deg:.3f}°")
        assert err_pct < tp and err_deg < td, (name, sim, want)
    err = abs(psi / float(ref.psi_op) - 1.0) * 100.0
    print(f"ψ_op: {err:.3f} %")
    assert err < tol_pct
