"""scripts/simulate (grid_sim.simulate.main): the npz it writes and its errors; the streaming simulator's chunking."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from grid_sim.emt import Scenario, Simulator, SourceStep, simulate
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
    assert json.loads(str(d["scenario"]))["gfm_frt"] is True


def test_gfm_frt_off_reaches_the_simulation(tmp_path: Path) -> None:
    # A GFM1 fault long enough for the unmodified droop to drift: the waveforms differ from FRT on.
    runs = {}
    for frt in ("on", "off"):
        out = tmp_path / f"{frt}.npz"
        assert main(["--source", "GFM1", "--mf", "0.5", "--rf", "5", "--duration", "0.3", "--prefault", "0.05",
                     "--gfm-frt", frt, "--out", str(out)]) == 0
        runs[frt] = np.load(out)
        assert json.loads(str(runs[frt]["scenario"]))["gfm_frt"] is (frt == "on")
    assert not np.allclose(runs["on"]["ia"][-100:], runs["off"]["ia"][-100:], rtol=0.0, atol=10.0)


def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--mf", "1.5", "--out", str(tmp_path / "x.npz")]) == 2
    assert "m_f" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--source", "VSM", "--out", str(tmp_path / "x.npz")])


@pytest.mark.parametrize("kwargs", [
    dict(source="SG", fault_type="AG", m_f=0.001, source_step=SourceStep(), trip_s=0.022),  # pi section 1
    dict(source="GFM1", fault_type="BC", m_f=0.999, trip_s=0.022),  # pi section 2
    dict(source="GFM2", fault_type="ABCG", m_f=0.3, sample_rate_hz=4800.0, trip_s=0.022),
])
def test_any_chunking_gives_the_whole_run(kwargs: dict) -> None:
    # The kernel keeps its ring, filter, control and decimation counters incrementally within a
    # call and derives them from the step counter at the start of each: chunks of one sample,
    # and chunk ends in the middle of every period, must give the whole run's bits.
    sc = Scenario(prefault_s=0.001, duration_s=0.04, breaker_time_s=0.005, **kwargs)
    whole = simulate(sc)
    sim = Simulator(sc)
    sizes = [1, 1, 2, 5, 13, 1, 7]
    parts = [sim.advance(n) for n in sizes]
    parts.append(sim.advance(sc.n_samples - sum(sizes)))
    for name in ("t_s", "v", "i", "i_source", "i_fault"):
        assert np.array_equal(np.concatenate([getattr(b, name) for b in parts]), getattr(whole, name)), name
    assert sim.events == whole.events and any(e.kind == "pole_open" for e in whole.events)


@pytest.mark.parametrize("args, words", [(["--rf", "inf"], "r_f_ohm"), (["--duration", "1e9"], "GiB")])
def test_nonsense_is_one_clear_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], args, words) -> None:
    assert main([*args, "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("rate_hz", [4000.0, 4800.0, 5000.0])
@pytest.mark.parametrize("steps", [2, 5, 20, 21])
def test_the_anti_alias_filter_is_scipy_s_kaiser_design(rate_hz: float, steps: int) -> None:
    # The simulator designs it with numpy alone (scipy.signal costs half a second to import).
    from scipy import signal

    from grid_sim.emt._decimate import anti_alias_fir

    ours = anti_alias_fir(rate_hz, steps)
    width = 0.2 * rate_hz / (0.5 * rate_hz * steps)
    numtaps, beta = signal.kaiserord(60.0, width)
    theirs = signal.firwin(numtaps | 1, 0.4 * rate_hz, window=("kaiser", beta), fs=rate_hz * steps)
    assert ours.shape == theirs.shape and np.allclose(ours, theirs / theirs.sum(), rtol=0.0, atol=1e-15)
    assert ours.sum() == pytest.approx(1.0, abs=1e-15)
