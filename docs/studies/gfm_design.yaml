# A design study: which GFM2 designs keep both TD21 criteria dependable and secure?
# 256 designs (a scrambled Sobol sequence, seed 1) over the virtual impedance and the limiter, each
# against a small fault matrix (3 distances × 2 resistances): 1536 cases, about a minute on 2 cores.
#   scripts/sweep --spec docs/studies/gfm_design.yaml --out out/gfm_design [--cluster 2]
duration_s: 0.5
fixed:
  source: GFM2
grid:
  m_f: [0.5, 0.75, 0.9]
  r_f_ohm: [0.0, 10.0]
design:
  method: sobol
  n: 256
  seed: 1
  dimensions:
    i_limit_pu: [1.1, 1.8]
    vi_x_over_r: [1.0, 15.0]
    vi_gain_scale: [0.5, 2.0]
    vi_time_constant_ms: [0.2, 3.0]
    gfm_frt: [true, false]
