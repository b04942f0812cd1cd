"""Maps of the analytical IQ network (SPEC §5) over the GFM's added source impedance ΔZs.

For each fault case (m_f, R_f) and a grid ΔR_s, ΔX_s ∈ [0, 60] Ω (220 kV side):
ψ_op − ψ_rst of the TD21 element (positive: it operates) and whether the
steady-state apparent impedance settles inside quadrilateral zone 1, with the
contour |I_s| = 1.2 pu (the GFM limiters' target) on top. Writes one PNG and
one .npz of the arrays per case.

    python -m iq_relay.maps --out DIR        (or scripts/maps --out DIR)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from grid_sim.system import DEFAULT_SYSTEM, TestSystem
from iq_relay.core import QuadSettings, iq_network, prefault, zone_contains

# SPEC §5: nine internal and six external cases.
INTERNAL = [(m_f, r_f) for m_f in (0.2, 0.5, 0.7) for r_f in (0.0, 5.0, 10.0)]
EXTERNAL = [(m_f, r_f) for m_f in (0.81, 0.9) for r_f in (0.0, 5.0, 10.0)]
REACH = 0.8  # SPEC §1: both relays reach 0.8 of the line


def case_maps(system: TestSystem, m_f: float, r_f_ohm: float, n_points: int,
              de_pu: float = 0.0) -> dict[str, np.ndarray]:
    """The arrays of one case; de_pu reduces the source EMF magnitude by that many pu at its angle."""
    axis = np.linspace(0.0, 60.0, n_points)
    dr, dx = np.meshgrid(axis, axis)  # rows: ΔX_s, columns: ΔR_s
    e_pre = prefault(system).e_source
    de_s_v = de_pu * system.v_base_phase_v * e_pre / abs(e_pre)
    sol = iq_network(system, m_f=m_f, r_f_ohm=r_f_ohm, dz_s_ohm=dr + 1j * dx, de_s_v=de_s_v, reach=REACH)
    quad = QuadSettings.from_line(system.line, 100.0 * system.f_hz, f_hz=system.f_hz,
                                  v_nominal_ll_v=system.v_base_ll_v, s_nominal_va=system.s_base_va)
    z_app = sol.apparent_impedance_ohm
    return dict(
        delta_r_ohm=axis, delta_x_ohm=axis,
        psi_margin_pu=(sol.psi_op - sol.psi_rst) / system.v_base_phase_v,
        zone1_inside=zone_contains(quad.zone1, quad.z1_ohm, z_app, True),
        i_s_pu=np.abs(sol.i_s) / system.i_base_a,
        apparent_impedance_ohm=z_app,
        m_f=np.array(m_f), r_f_ohm=np.array(r_f_ohm), de_pu=np.array(de_pu),
    )


def draw(maps: dict[str, np.ndarray], path: Path, i_limit_pu: float, dpi: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, TwoSlopeNorm

    r, x = maps["delta_r_ohm"], maps["delta_x_ohm"]
    m_f, r_f = float(maps["m_f"]), float(maps["r_f_ohm"])
    margin = maps["psi_margin_pu"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    bound = max(float(np.abs(margin).max()), 1e-6)
    mesh = ax1.pcolormesh(r, x, margin, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -bound, bound), shading="auto")
    fig.colorbar(mesh, ax=ax1, label=r"$\psi_{op}-\psi_{rst}$ (pu of $V_{\phi,base}$, RMS)")
    if margin.min() < 0.0 < margin.max():
        ax1.contour(r, x, margin, levels=[0.0], colors="k", linestyles="--", linewidths=1.0)
    ax1.set_title(r"TD21: $\psi_{op}-\psi_{rst}$ (> 0 operates; dashed: 0)")
    inside = maps["zone1_inside"].astype(float)
    mesh2 = ax2.pcolormesh(r, x, inside, cmap=ListedColormap(["#d9d9d9", "#2b8cbe"]), vmin=0, vmax=1,
                           shading="auto")
    bar = fig.colorbar(mesh2, ax=ax2, ticks=[0.25, 0.75])
    bar.ax.set_yticklabels(["outside", "inside"])
    ax2.set_title("Quadrilateral: steady state in zone 1")
    for ax in (ax1, ax2):
        i_s = maps["i_s_pu"]
        if i_s.min() < i_limit_pu < i_s.max():
            cs = ax.contour(r, x, i_s, levels=[i_limit_pu], colors="#e6550d", linewidths=1.6)
            ax.clabel(cs, fmt={i_limit_pu: rf"$|I_s|$ = {i_limit_pu:g} pu"}, fontsize=8)
        else:
            # Say so rather than leave the reader looking for the contour.
            side = ">" if i_s.min() >= i_limit_pu else "<"
            ax.text(0.98, 0.97, rf"$|I_s|$ {side} {i_limit_pu:g} pu on the whole map", transform=ax.transAxes,
                    ha="right", va="top", fontsize=8, color="#e6550d",
                    bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))
        ax.set_xlabel(r"$\Delta R_s$ (Ω, 220 kV side)")
        ax.set_ylabel(r"$\Delta X_s$ (Ω, 220 kV side)")
        ax.set_aspect("equal")
    kind = "internal" if m_f < REACH else "external"
    fig.suptitle(rf"Balanced fault at $m_f$ = {m_f:g} ({kind}, reach {REACH:g}), $R_f$ = {r_f:g} Ω, "
                 rf"$\Delta E_s$ = {float(maps['de_pu']):g} pu")
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="maps", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="directory for the PNG and .npz files")
    parser.add_argument("--points", type=int, default=241, help="grid points per axis (default 241: 0.25 Ω)")
    parser.add_argument("--de-pu", type=float, default=0.0,
                        help="EMF reduction ΔE_s in pu, at the pre-fault EMF angle (default 0)")
    parser.add_argument("--dpi", type=int, default=150)
    args = parser.parse_args(argv)
    if args.points < 2:
        parser.error("--points must be >= 2")
    args.out.mkdir(parents=True, exist_ok=True)
    system = DEFAULT_SYSTEM
    for m_f, r_f in INTERNAL + EXTERNAL:
        maps = case_maps(system, m_f, r_f, args.points, args.de_pu)
        stem = f"map_mf{m_f:g}_rf{r_f:g}"
        np.savez_compressed(args.out / f"{stem}.npz", **maps)
        draw(maps, args.out / f"{stem}.png", system.i_limit_pu, args.dpi)
        print(args.out / f"{stem}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
