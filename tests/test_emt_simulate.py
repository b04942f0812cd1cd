"""scripts/simulate (grid_sim.simulate.main): the npz it writes and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from grid_sim.simulate import main


def test_writes_relay_bus_waveforms(tmp_path: Path) -> None:
    out = tmp_path / "run.npz"
    assert main(["--source", "GFM2", "--fault", "ABCG", "--mf", "0.7", "--rf", "5", "--duration", "0.1",
                 "--prefault", "0.05", "--out", str(out)]) == 0
    d = np.load(out)
    for key in ("t_s", "va", "vb", "vc", "ia", "ib", "ic", "fault_inception_s", "sample_rate_hz", "scenario"):
        assert key in d
    assert d["va"].shape == (500,) and float(d["sample_rate_hz"]) == 5000.0
    assert 0.05 <= float(d["fault_inception_s"]) < 0.07
    assert json.loads(str(d["scenario"]))["source"] == "GFM2"


def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--mf", "1.5", "--out", str(tmp_path / "x.npz")]) == 2
    assert "m_f" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--source", "VSM", "--out", str(tmp_path / "x.npz")])
