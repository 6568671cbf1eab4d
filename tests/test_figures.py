"""Flight figures and CSV logs (octo_common.figures)."""

from __future__ import annotations

import csv
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from octo_common.figures import REQUIRED_COLUMNS, read_csv_log, write_figures

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MIN_PNG_BYTES = 10_000
N_ROWS = 400
FAULT_TIME = 20.0
FAILED_ROTORS = (2, 4, 6, 8)

ALWAYS = ["trajectory.png", "states.png", "rotor_speeds.png", "effectiveness.png"]


def synthetic_flight(*, faulty: bool, optional: bool = True, offset: float = 0.0) -> dict:
    """A plausible 95 s flight: climb, square in x/y, land; failures at 20 s."""
    t = np.linspace(0.0, 95.0, N_ROWS)
    climb = np.clip(t / 10.0, 0.0, 1.0) - np.clip((t - 75.0) / 10.0, 0.0, 1.0)
    z_ref = -10.0 * climb
    x_ref = np.where((t >= 15.0) & (t < 55.0), 5.0, 0.0)
    y_ref = np.where((t >= 35.0) & (t < 65.0), 5.0, 0.0)
    smooth = np.exp(-0.1 * t)
    flight = {
        "t": t,
        "x": x_ref * (1.0 - 0.3 * smooth) + offset,
        "y": y_ref * (1.0 - 0.3 * smooth) - offset,
        "z": z_ref + 0.05 * np.sin(0.5 * t) + offset,
        "phi": 0.05 * np.sin(0.3 * t),
        "theta": -0.05 * np.cos(0.2 * t) + offset,
        "psi": 0.01 * np.sin(0.1 * t),
        "vx": 0.1 * np.cos(0.2 * t),
        "vy": 0.1 * np.sin(0.2 * t),
        "vz": -0.5 * np.cos(0.3 * t),
        "p": 0.02 * np.cos(0.3 * t),
        "q": 0.01 * np.sin(0.2 * t),
        "r": 0.001 * np.cos(0.1 * t),
    }
    failed = faulty & (t >= FAULT_TIME)
    for rotor in range(1, 9):
        healthy = 225.56 + 5.0 * np.sin(0.4 * t + rotor)
        is_failed = rotor in FAILED_ROTORS
        if is_failed:
            w = np.where(failed, 0.0, 1.0)
        else:
            w = np.ones_like(t)
        boost = 1.0 + np.where(failed & (not is_failed), 0.41, 0.0)
        flight[f"omega{rotor}"] = healthy * boost * np.sqrt(w)
        flight[f"w_est{rotor}"] = np.where(t >= FAULT_TIME + 0.05, w, 1.0) if is_failed else w
        if optional:
            flight[f"w_true{rotor}"] = w
    if optional:
        flight.update(
            x_ref=x_ref, y_ref=y_ref, z_ref=z_ref,
            phi_c=0.04 * np.sin(0.3 * t), theta_c=-0.04 * np.cos(0.2 * t),
            psi_c=np.zeros_like(t),
            nu1=-9.8 + 0.3 * np.sin(0.5 * t), nu2=0.5 * np.sin(0.7 * t),
            nu3=0.4 * np.cos(0.6 * t), nu4=0.05 * np.sin(0.2 * t),
        )
    return flight


def assert_valid_pngs(paths, names):
    assert sorted(p.name for p in paths) == sorted(names)
    for path in paths:
        assert path.is_file()
        data = path.read_bytes()
        assert data[:8] == PNG_SIGNATURE, path
        assert len(data) > MIN_PNG_BYTES, (path, len(data))


def test_fault_run_with_twin_writes_every_figure(tmp_path):
    run = synthetic_flight(faulty=True, offset=0.0)
    twin = synthetic_flight(faulty=False, offset=1e-4)
    out = tmp_path / "figs" / "r2468"
    paths = write_figures(out, run, twin, title="r2468",
                          events=[(FAULT_TIME, "rotors 2,4,6,8 fail")])
    assert_valid_pngs(paths, ALWAYS + ["virtual_controls.png", "deviation.png"])
    assert all(p.parent == out for p in paths)


def test_without_twin_there_is_no_deviation_figure(tmp_path):
    paths = write_figures(tmp_path, synthetic_flight(faulty=False))
    assert_valid_pngs(paths, ALWAYS + ["virtual_controls.png"])


def test_without_nu_columns_no_virtual_controls_figure(tmp_path):
    run = synthetic_flight(faulty=True, optional=False)
    twin = synthetic_flight(faulty=False, optional=False)
    paths = write_figures(tmp_path, run, twin)
    assert_valid_pngs(paths, ALWAYS + ["deviation.png"])
    assert not (tmp_path / "virtual_controls.png").exists()


def with_estimate(flight: dict, error: float) -> dict:
    """The flight as one flown on an estimate: ``x_est .. r_est`` off the truth."""
    from octo_common.flight_log import ESTIMATE_COLUMNS, STATE_COLUMNS
    out = dict(flight)
    for i, (c, e) in enumerate(zip(STATE_COLUMNS, ESTIMATE_COLUMNS)):
        out[e] = flight[c] + error * np.sin(0.2 * flight["t"] + i)
    return out


def test_a_flight_on_an_estimate_gets_the_estimation_error_figure(tmp_path):
    run = with_estimate(synthetic_flight(faulty=True), 0.01)
    twin = with_estimate(synthetic_flight(faulty=False, offset=1e-4), 0.02)
    paths = write_figures(tmp_path, run, twin)
    assert_valid_pngs(paths, ALWAYS + ["virtual_controls.png", "deviation.png",
                                       "estimation_error.png"])
    # without the estimate's columns there is none
    paths = write_figures(tmp_path / "truth", synthetic_flight(faulty=False))
    assert not (tmp_path / "truth" / "estimation_error.png").exists()


def test_twin_identical_to_run_still_draws_deviation(tmp_path):
    run = synthetic_flight(faulty=False)
    paths = write_figures(tmp_path, run, dict(run))
    assert (tmp_path / "deviation.png") in paths


def test_missing_required_column_is_named(tmp_path):
    run = synthetic_flight(faulty=False)
    del run["omega5"]
    with pytest.raises(ValueError, match="omega5"):
        write_figures(tmp_path, run)


def test_ragged_columns_are_rejected(tmp_path):
    run = synthetic_flight(faulty=False)
    run["x"] = run["x"][:-1]
    with pytest.raises(ValueError, match="x"):
        write_figures(tmp_path, run)


def test_missing_matplotlib_raises_runtime_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(RuntimeError, match=r"pip install 'octo-smc-sitl\[plot\]'"):
        write_figures(tmp_path, synthetic_flight(faulty=False))


def write_csv(path, flight):
    names = list(flight)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for row in zip(*(flight[name] for name in names)):
            writer.writerow([repr(float(value)) for value in row])


def test_csv_round_trip(tmp_path):
    flight = synthetic_flight(faulty=True)
    path = tmp_path / "flight.csv"
    write_csv(path, flight)
    loaded = read_csv_log(path)
    assert set(loaded) == set(flight)
    assert set(REQUIRED_COLUMNS) <= set(loaded)
    for name, values in flight.items():
        np.testing.assert_array_equal(loaded[name], values)
    paths = write_figures(tmp_path / "figs", loaded)
    assert (tmp_path / "figs" / "states.png") in paths


def test_missing_csv_raises_value_error_with_file_name(tmp_path):
    path = tmp_path / "no_such_log.csv"
    with pytest.raises(ValueError, match="no_such_log.csv"):
        read_csv_log(path)


@pytest.mark.parametrize(
    "text, reason",
    [
        ("", "empty"),
        ("t,x\n0,1\n1\n", "line 3"),
        ("t,x\n0,abc\n", "abc"),
        ("t,t\n0,1\n", "repeated"),
    ],
)
def test_garbled_csv_raises_value_error_with_file_name(tmp_path, text, reason):
    path = tmp_path / "garbled.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=reason) as excinfo:
        read_csv_log(path)
    assert "garbled.csv" in str(excinfo.value)


def test_blank_cells_read_as_nan_and_a_header_alone_as_no_rows(tmp_path):
    """The two readers behind read_csv_log: a table of numbers (numpy's parser) and the
    cell-by-cell one it hands anything else to."""
    path = tmp_path / "log.csv"
    path.write_text("t,x\n0,\n1,2.5\n")
    loaded = read_csv_log(path)
    np.testing.assert_array_equal(loaded["t"], [0.0, 1.0])
    np.testing.assert_array_equal(loaded["x"], [np.nan, 2.5])
    path.write_text("t,x\n")
    assert {k: v.shape for k, v in read_csv_log(path).items()} == {"t": (0,), "x": (0,)}


def test_the_readme_figures_script_runs(tmp_path):
    """docs/make_figures.py (the README's figures) on a shorter part of each scenario."""
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parent.parent / "docs" / "make_figures.py"
    out = subprocess.run([sys.executable, str(script), "--out", str(tmp_path),
                          "--duration", "22"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["r2468_half_r13_deviation.png", "r2468_half_r13_effectiveness.png",
                     "r2468_rotor_speeds.png", "r2468_states.png"]
