"""Relay cores on unbalanced signals against closed forms: what the balanced tests cannot see.

Written from the mutation run (docs/mutation.md): with balanced faults I0 = 0,
so the zero-sequence compensation of the LG loops (TD21's a_r0, a_l0 terms,
the quadrilateral's k0·3I0) and the phase indexing of the loops are never
exercised. Here the voltages come from a phase-domain model of the line
(self and mutual impedances, Zs = (Z0 + 2Z1)/3, Zm = (Z0 − Z1)/3), which is
independent of the sequence-domain compensation the relays use; a fault
exactly at the reach point must then give a zero operating quantity in every
loop, and the quadrilateral must measure m·Z1 in every loop, whatever the
currents.
"""

from __future__ import annotations

import cmath
import dataclasses
import math

import numpy as np
import pytest

from grid_sim.system import DEFAULT_SYSTEM
from iq_relay.core import (QuadSettings, TD21Settings, quad_initial_state, quad_step, zone_contains,
                           zone_polygon)
from iq_relay.core._td21 import _psi_kernel

S = DEFAULT_SYSTEM
FS = 5000.0
W = 2 * math.pi * 50.0
TD21 = TD21Settings.from_line(S.line, FS)
QUAD = QuadSettings.from_line(S.line, FS)


def phase_matrices(r1, l1, r0, l0, m):
    """R and L (3 × 3) of m of the line in the phase domain: self (Z0 + 2Z1)/3, mutual (Z0 − Z1)/3."""
    def matrix(x1, x0):
        return m * ((x0 + 2 * x1) / 3 * np.eye(3) + (x0 - x1) / 3 * (np.ones((3, 3)) - np.eye(3)))
    return matrix(r1, r0), matrix(l1, l0)


def unbalanced_currents(t, seed):
    """Three unrelated 50 Hz phase currents (a ground fault's: I0 ≠ 0) and their exact derivatives."""
    rng = np.random.default_rng(seed)
    amp, ph = rng.uniform(200.0, 3000.0, 3), rng.uniform(-math.pi, math.pi, 3)
    arg = W * t[:, None] + ph
    return amp * np.cos(arg), -W * amp * np.sin(arg)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_td21_operating_quantity_vanishes_for_a_fault_at_the_reach_in_every_loop(seed):
    # ψ_op = |Δv − drop to the reach|: zero when Δv is exactly the drop along m_reach of the line.
    t = np.arange(40) / FS
    di, ddi = unbalanced_currents(t, seed)
    r, l = phase_matrices(TD21.r1_ohm, TD21.l1_h, TD21.r0_ohm, TD21.l0_h, TD21.reach)
    dv = di @ r.T + ddi @ l.T
    # Reference part: the same shape scaled, so ψ_rst = K · |that drop mismatch| is known too.
    v_ref = 1.7 * dv + 1000.0
    i_ref, di_ref = 1.7 * di, 1.7 * ddi
    xm = np.concatenate((dv, di, v_ref, i_ref), axis=1)
    dx = np.concatenate((np.zeros_like(dv), ddi, np.zeros_like(dv), di_ref), axis=1)
    drop = TD21.drop_coefficients
    psi_op, psi_rst = _psi_kernel(xm, dx, drop[0], drop[1], drop[2], drop[3], drop[4])
    scale = np.abs(dv).max()
    np.testing.assert_allclose(psi_op, 0.0, atol=1e-9 * scale)
    # The reference is 1.7 × the reach drop plus 1000 V on each phase: the LG loops see 1000 V, the LL none.
    np.testing.assert_allclose(psi_rst[:, :3], TD21.k_restraint * 1000.0, rtol=1e-9)
    np.testing.assert_allclose(psi_rst[:, 3:], 0.0, atol=1e-9 * scale)


def test_td21_operating_quantity_is_the_drop_beyond_the_reach_per_loop():
    # A fault at 1.25 × the reach: ψ_op of loop AG is |0.25 × the reach drop of loop AG| (hand
    # calculation with the phase-domain matrices), of loop AB |0.25 × (drop_a − drop_b)|.
    t = np.arange(40) / FS
    di, ddi = unbalanced_currents(t, 7)
    r, l = phase_matrices(TD21.r1_ohm, TD21.l1_h, TD21.r0_ohm, TD21.l0_h, TD21.reach)
    drop_reach = di @ r.T + ddi @ l.T
    dv = 1.25 * drop_reach
    xm = np.concatenate((dv, di, dv, di), axis=1)
    dx = np.concatenate((np.zeros_like(dv), ddi, np.zeros_like(dv), ddi), axis=1)
    drop = TD21.drop_coefficients
    psi_op, _ = _psi_kernel(xm, dx, drop[0], drop[1], drop[2], drop[3], drop[4])
    expected_lg = 0.25 * np.abs(drop_reach)
    expected_ll = 0.25 * np.abs(drop_reach - np.roll(drop_reach, -1, axis=1))
    scale = np.abs(drop_reach).max()
    np.testing.assert_allclose(psi_op[:, :3], expected_lg, atol=1e-9 * scale)
    np.testing.assert_allclose(psi_op[:, 3:], expected_ll, atol=1e-9 * scale)


@pytest.mark.parametrize("mimic", [True, False])
@pytest.mark.parametrize("m", [0.3, 0.95])
def test_quad_measures_m_z1_in_every_loop_for_unbalanced_currents(m, mimic):
    # Steady-state voltages of a bolted fault at m: v = R i + L di/dt along m of the line (phase
    # domain). Every loop's impedance, with k0·3I0 on the LG loops, is then m·Z1 (any currents).
    settings = QUAD if mimic else QuadSettings.from_line(S.line, FS, mimic=False)
    n = 6 * QUAD.samples_per_cycle
    t = np.arange(n) / FS
    i, di = unbalanced_currents(t, 3)
    r, l = phase_matrices(QUAD.r1_ohm, QUAD.l1_h, QUAD.r0_ohm, QUAD.l0_h, m)
    v = i @ r.T + di @ l.T
    out, _ = quad_step(settings, quad_initial_state(settings), v, i)
    z_end = out.apparent_impedance[-1]
    np.testing.assert_allclose(z_end, m * QUAD.z1_ohm, rtol=2e-3)


@pytest.mark.parametrize("loop, phases", [(0, (0,)), (1, (1,)), (2, (2,)), (3, (0, 1)), (4, (1, 2)), (5, (2, 0))])
def test_quad_trips_only_the_faulted_loop_in_zone1(loop, phases):
    # The faulted loop sees m·Z1 with m = 0.5 (inside zone 1); a healthy phase carries load current at
    # nominal voltage (hundreds of ohms: outside). Catches loops wired to the wrong phase or zone.
    n = 8 * QUAD.samples_per_cycle
    t = np.arange(n) / FS
    v_nom = 220e3 / math.sqrt(3) * math.sqrt(2)
    shift = np.array([0.0, -2 * math.pi / 3, 2 * math.pi / 3])
    v = v_nom * np.cos(W * t[:, None] + shift)
    i = 300.0 * np.cos(W * t[:, None] + shift - 0.2)  # load: |Z| ≈ 420 Ω
    z_fault = 0.5 * QUAD.z1_ohm
    i_fault = 8000.0
    if len(phases) == 1:
        a = phases[0]
        # A phase-to-ground fault: v_a = m Z1 (I_a + k0·3I0), 3I0 the sum of the phase currents.
        i[:, a] = i_fault * np.cos(W * t - 1.3 + shift[a])
        ia = i_fault * np.exp(1j * (shift[a] - 1.3))  # phasor of the faulted phase, peak
        i_other = sum(300.0 * np.exp(1j * (shift[b] - 0.2)) for b in range(3) if b != a)
        i0x3 = ia + i_other
        va = z_fault * (ia + QUAD.k0 * i0x3)
        v[:, a] = np.real(va * np.exp(1j * W * t))
    else:
        a, b = phases
        # A phase-to-phase fault: I_b = −I_a, v_a − v_b = m Z1 (I_a − I_b); the mid-point stays at
        # the healthy phases' neutral so the LG loops do not see the fault.
        ia = i_fault * np.exp(1j * (shift[a] - 1.3 - math.pi / 6))
        i[:, a] = np.real(ia * np.exp(1j * W * t))
        i[:, b] = -i[:, a]
        mid = -0.5 * v_nom * np.exp(1j * shift[3 - a - b])
        va = mid + z_fault * ia
        vb = mid - z_fault * ia
        v[:, a] = np.real(va * np.exp(1j * W * t))
        v[:, b] = np.real(vb * np.exp(1j * W * t))
    out, _ = quad_step(QUAD, quad_initial_state(QUAD), v, i)
    assert out.apparent_impedance[-1, loop] == pytest.approx(z_fault, rel=2e-3)
    tripped = out.operated["zone1"][-1]
    assert tripped[loop]
    # Healthy LG loops (phases not in the fault) must not trip: they see load impedance.
    for healthy in {0, 1, 2} - set(phases):
        assert not tripped[healthy], (healthy, out.apparent_impedance[-1])


def test_zone_polygon_vertices_lie_on_the_boundary_the_element_uses():
    # The plotted quadrilateral and the relay's half-planes must be the same zone: points just
    # inside each vertex (towards the centroid) are inside, points just outside are not.
    z1 = QUAD.z1_ohm
    for ground in (True, False):
        poly = zone_polygon(QUAD.zone1, z1, ground)
        assert len(poly) >= 4
        centre = poly.mean()
        inward = poly + 1e-3 * (centre - poly)
        outward = poly - 1e-3 * (centre - poly)
        assert zone_contains(QUAD.zone1, z1, inward, ground).all()
        assert not zone_contains(QUAD.zone1, z1, outward, ground).any()
    # The directional corner is the origin (both directional lines pass through it).
    assert np.abs(zone_polygon(QUAD.zone1, z1, True)).min() < 1e-9


def test_directional_boundary_wider_than_180_degrees_is_an_angle_test():
    # dir −90° … 120° (span 210°, tested by angle rather than two half-planes): a point at 100°
    # is forward, one at 150° (inside the blinders and under the reach) is not.
    zone = dataclasses.replace(QUAD.zone1, dir_min_deg=-90.0, dir_max_deg=120.0)
    z1 = QUAD.z1_ohm
    forward, behind = 5.0 * cmath.exp(1j * math.radians(100.0)), 5.0 * cmath.exp(1j * math.radians(150.0))
    low = 3.0 * cmath.exp(1j * math.radians(-80.0))  # inside the span, near its lower edge
    inside = zone_contains(zone, z1, np.array([forward, behind, low]), True)
    assert inside.tolist() == [True, False, True]


@pytest.mark.parametrize("cutoff", [50.0, 2500.0])
def test_lowpass_cutoff_at_the_fundamental_or_at_nyquist_is_refused(cutoff):
    # The SPEC §2 low-pass must lie strictly between f and fs/2: at the fundamental it takes 3 dB and
    # 45° off the very phasors the relays measure (a second-order Butterworth: |H| = 1/√2 there); at
    # fs/2 the bilinear pre-warp tan(π fc/fs) is infinite. Catches a boundary test that lets either in.
    from iq_relay.core import FrontEndSettings, SettingError

    with pytest.raises(SettingError, match="cutoff_hz"):
        FrontEndSettings(fs_hz=FS, dv_pickup_v=1000.0, di_pickup_a=100.0, cutoff_hz=cutoff)
    with pytest.raises(SettingError, match="cutoff_hz"):
        dataclasses.replace(QUAD, cutoff_hz=cutoff)
    # Just inside both bounds is a valid setting.
    for ok in (50.001, 2499.999):
        FrontEndSettings(fs_hz=FS, dv_pickup_v=1000.0, di_pickup_a=100.0, cutoff_hz=ok)


def test_current_supervision_is_exact_at_the_threshold():
    # The quadrilateral's supervision |I| >= i_min decides most samples from |I|² against a band
    # i_min²·(1 ± 1e-9) and asks hypot only inside it; the answer must be abs(I) >= i_min bit for bit.
    # Catches a band that is not around i_min² (a bound on the wrong side: currents a few 1e-10
    # above i_min refused, or below it accepted) or a fast path taken where |I|² is not exact.
    from iq_relay.core._quad import _squared_bounds, _supervised

    rng = np.random.default_rng(5)
    for i_min in (QUAD.i_min_a, 1.0, 1e-90, 3e99):
        bounds = _squared_bounds(i_min)
        rel = np.concatenate((np.linspace(-3e-9, 3e-9, 61), rng.uniform(-1e-8, 1e-8, 200), [0.0, -1e-16, 1e-16]))
        for r in rel:
            for ang in (0.0, 0.7, 2.0):
                amps = complex(i_min * (1.0 + r) * math.cos(ang), i_min * (1.0 + r) * math.sin(ang))
                assert _supervised(amps, i_min, bounds) == (abs(amps) >= i_min), (i_min, r, ang)


def test_directional_lines_are_limited_to_the_forward_half_plane_and_its_rim():
    # dir_min_deg ∈ [−90°, dir_max), dir_max ≤ 180°: the lower directional line may lie at most along
    # the −jX axis. Catches a bound moved by a degree (−91° accepted, or −90° refused).
    from iq_relay.core import SettingError

    dataclasses.replace(QUAD.zone1, dir_min_deg=-90.0)
    dataclasses.replace(QUAD.zone1, dir_max_deg=180.0)
    for bad in (dict(dir_min_deg=-90.5), dict(dir_max_deg=180.5), dict(dir_min_deg=30.0, dir_max_deg=30.0)):
        with pytest.raises(SettingError, match="dir_min_deg"):
            dataclasses.replace(QUAD.zone1, **bad)


def test_closed_forms_default_to_the_relays_default_reach_and_restraint():
    # The SPEC §5 network solutions (closed forms and nodal) called without reach / k_restraint must
    # describe the relay as shipped (TD21Settings.from_line: reach 0.8, K = 1): ψ_rst = K·|V_pre −
    # reach·Zℓ·I_pre|, and both solutions give the same ψ_op and ψ_rst. Catches a default moved in one
    # of them (the maps and trajectories use the defaults, and would then show another relay).
    from iq_lab.analytical import iq_network, iq_network_nodal, prefault

    op = prefault(S)
    zl = S.z_line1_ohm
    expected_rst = TD21.k_restraint * abs(op.v_bus1 - TD21.reach * zl * op.i_bus1)
    for m_f, r_f in ((0.3, 0.0), (0.9, 10.0)):
        closed, nodal = iq_network(S, m_f=m_f, r_f_ohm=r_f), iq_network_nodal(S, m_f=m_f, r_f_ohm=r_f)
        for sol in (closed, nodal):
            assert float(sol.psi_rst) == pytest.approx(expected_rst, rel=1e-9)
            expected_op = abs(sol.delta_v_s - TD21.reach * zl * sol.delta_i_s)
            assert float(sol.psi_op) == pytest.approx(expected_op, rel=1e-9)
        assert float(nodal.psi_op) == pytest.approx(float(closed.psi_op), rel=1e-9)


def test_zone_polygon_refuses_a_directional_span_above_180_degrees():
    # A span above 180° is not convex: zone_polygon (plots, distances to the boundary) must refuse it rather
    # than draw a wrong quadrilateral. Catches a span computed as dir_max + dir_min (−90 … 100: 10°, drawn).
    z1 = QUAD.z1_ohm
    for lo, hi in ((-90.0, 100.0), (-20.0, 170.0)):
        with pytest.raises(ValueError, match="180"):
            zone_polygon(dataclasses.replace(QUAD.zone1, dir_min_deg=lo, dir_max_deg=hi), z1, True)
    zone_polygon(dataclasses.replace(QUAD.zone1, dir_min_deg=-60.0, dir_max_deg=120.0), z1, True)  # exactly 180°


_A = cmath.exp(2j * math.pi / 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_phase_selection_releases_the_ground_loop_of_the_i2_over_i0_sector(seed):
    # Phase currents built from their sequence components (Fortescue: I_a = I0 + I1 + I2,
    # I_b = I0 + a² I1 + a I2, I_c = I0 + a I1 + a² I2) with ∠(I2/I0) = θ: the selection releases A for
    # |θ| < 60°, B for −180° < θ < −60°, C for 60° < θ < 180° (sectors around 0°, −120°, +120°), whatever
    # the phase of I0 and the positive sequence; and nothing below the residual ratio. Catches a wrong
    # imaginary part of I2·conj(I0), a swapped sector, or a residual test on the wrong side.
    from iq_relay.core._quad import _released_ground_loop

    rng = np.random.default_rng(seed)
    for theta in np.arange(-175.0, 180.0, 5.0):
        if abs(abs(theta) - 60.0) < 1.0:
            continue  # the sector boundaries themselves
        i0 = rng.uniform(200.0, 3000.0) * cmath.exp(1j * rng.uniform(-math.pi, math.pi))
        i1 = rng.uniform(0.0, 3.0) * abs(i0) * cmath.exp(1j * rng.uniform(-math.pi, math.pi))
        i2 = rng.uniform(0.3, 2.0) * abs(i0) * cmath.exp(1j * math.radians(theta)) * i0 / abs(i0)
        i_ph = np.array([i0 + i1 + i2, i0 + _A**2 * i1 + _A * i2, i0 + _A * i1 + _A**2 * i2])
        expected = 0 if abs(theta) < 60.0 else (1 if theta < 0.0 else 2)
        assert _released_ground_loop(i_ph, 0.1) == expected, theta
        # The same currents with a residual below the ratio (|3I0| / max |I_phase|) release no ground loop.
        ratio = abs(3 * i0) / np.abs(i_ph).max()
        assert _released_ground_loop(i_ph, ratio * 0.99) == expected
        if ratio * 1.01 < 1.0:
            assert _released_ground_loop(i_ph, ratio * 1.01) == -1


@pytest.mark.parametrize("healthy", [0, 1, 2], ids=["BCG", "CAG", "ABG"])
def test_an_llg_faults_ground_loop_stays_out_while_the_opposite_phase_to_phase_loop_is_inside(healthy):
    # An LLG fault selects the ground loop of its healthy phase h (∠(I2/I0) in h's sector) and that loop can
    # look inside zone 1; the phase-to-phase loop of the two faulted phases (the one opposite h) measures the
    # fault, and while it is inside the ground loop is not released. Built so that h's ground loop and the
    # opposite loop are inside and the loop from h to the next phase is far outside: catches the opposite
    # loop's index off by one (the selection would then release h's ground loop).
    from iq_relay.core._quad import _released_ground_loop

    n = 8 * QUAD.samples_per_cycle
    t = np.arange(n) / FS
    p, q = (healthy + 1) % 3, (healthy + 2) % 3
    i0 = 1500.0 * cmath.exp(-1.4j)
    i2 = i0 * _A ** (-healthy) * 1.1  # ∠(I2a/I0) = 0°, −120°, +120° for h = A, B, C
    i1 = 5000.0 * cmath.exp(-1.2j)
    i_ph = np.array([i0 + i1 + i2, i0 + _A**2 * i1 + _A * i2, i0 + _A * i1 + _A**2 * i2])
    assert _released_ground_loop(i_ph, QUAD.residual_ratio) == healthy
    z_in, z_out = 0.4 * QUAD.z1_ohm, 300.0 * cmath.exp(0.5j)
    v_ph = np.zeros(3, complex)
    v_ph[healthy] = z_in * (i_ph[healthy] + QUAD.k0 * i_ph.sum())
    v_ph[p] = v_ph[healthy] - z_out * (i_ph[healthy] - i_ph[p])
    v_ph[q] = v_ph[p] - z_in * (i_ph[p] - i_ph[q])
    v = np.real(v_ph[None, :] * np.exp(1j * W * t)[:, None])
    i = np.real(i_ph[None, :] * np.exp(1j * W * t)[:, None])
    out, _ = quad_step(QUAD, quad_initial_state(QUAD), v, i)
    z = out.apparent_impedance[-1]
    opposite, next_loop = 3 + p, 3 + healthy
    assert z[healthy] == pytest.approx(z_in, rel=2e-3) and z[opposite] == pytest.approx(z_in, rel=2e-3)
    assert z[next_loop] == pytest.approx(z_out, rel=2e-3)
    assert zone_contains(QUAD.zone1, QUAD.z1_ohm, np.array([z[healthy]]), True)[0]  # inside, were it released
    pickup = out.pickup["zone1"][-1]
    assert pickup[opposite] and not pickup[next_loop]
    assert not pickup[healthy]
    assert not pickup[[g for g in range(3) if g != healthy]].any()  # not selected at all


@pytest.mark.parametrize("phase", [0, 1, 2])
def test_a_ground_loop_beyond_zone_1_but_within_zone_2_picks_up_in_zone_2_only(phase):
    # An LG fault at the remote bus (m = 1.0: beyond zone 1's 0.8, within zone 2's 1.2), the selected ground
    # loop measuring Z1: zone 2 picks up, zone 1 does not. Catches a ground loop tested against the other
    # zone's quadrilateral.
    n = 8 * QUAD.samples_per_cycle
    t = np.arange(n) / FS
    i0 = 1200.0 * cmath.exp(-1.3j)
    i2 = i0 * _A ** (-phase)  # ∠(I2a/I0) in the faulted phase's sector
    i1 = i2 + 300.0 * cmath.exp(-0.2j) * _A ** (-phase)  # the fault's share plus a load current
    i_ph = np.array([i0 + i1 + i2, i0 + _A**2 * i1 + _A * i2, i0 + _A * i1 + _A**2 * i2])
    v_nom = 220e3 / math.sqrt(3) * math.sqrt(2)
    v_ph = v_nom * np.array([1.0, _A**2, _A])
    v_ph[phase] = 1.0 * QUAD.z1_ohm * (i_ph[phase] + QUAD.k0 * i_ph.sum())
    v = np.real(v_ph[None, :] * np.exp(1j * W * t)[:, None])
    i = np.real(i_ph[None, :] * np.exp(1j * W * t)[:, None])
    out, _ = quad_step(QUAD, quad_initial_state(QUAD), v, i)
    assert out.apparent_impedance[-1, phase] == pytest.approx(QUAD.z1_ohm, rel=2e-3)
    assert out.pickup["zone2"][-1, phase] and not out.pickup["zone1"][-1, phase]
    assert not out.pickup["zone1"][-1, :3].any() and out.pickup["zone2"][-1, :3].tolist().count(True) == 1
