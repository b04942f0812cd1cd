"""scripts/maps: the fifteen cases of SPEC §5 drawn and saved, arrays consistent with the model."""

from __future__ import annotations

import numpy as np
import pytest

from grid_sim.system import DEFAULT_SYSTEM
from iq_relay import maps
from iq_relay.core import iq_network


def test_maps_writes_every_case(tmp_path):
    assert maps.main(["--out", str(tmp_path), "--points", "5", "--dpi", "40"]) == 0
    cases = maps.INTERNAL + maps.EXTERNAL
    assert len(cases) == 15
    for m_f, r_f in cases:
        stem = f"map_mf{m_f:g}_rf{r_f:g}"
        assert (tmp_path / f"{stem}.png").stat().st_size > 0
        data = np.load(tmp_path / f"{stem}.npz")
        assert data["psi_margin_pu"].shape == (5, 5)
        # The corner ΔZs = 0 is the SG case: the same numbers as the model gives directly.
        sg = iq_network(DEFAULT_SYSTEM, m_f=m_f, r_f_ohm=r_f)
        margin = (sg.psi_op - sg.psi_rst) / DEFAULT_SYSTEM.v_base_phase_v
        assert data["psi_margin_pu"][0, 0] == pytest.approx(float(margin), rel=1e-12)
        assert bool(data["zone1_inside"][0, 0]) == (m_f < 0.8)  # the SG settings hold at ΔZs = 0


def test_maps_needs_out(capsys):
    with pytest.raises(SystemExit):
        maps.main([])
    assert "--out" in capsys.readouterr().err
