"""A lost vehicle ends its flight cleanly through both processes, in lockstep and in
real time, as in process: rotors 1-4 fail in a hover (no hover is left, SPEC §13).
Without a ground the flight ends at the loss; with one the motors are cut and the flight
ends on the ground.  The lockstep log is the in-process flight's, row for row; in real
time the loss comes at the in-process flight's time, give or take the loop's jitter.
The metrics say lost, and why."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from octo_common.flight_log import read_csv_log
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from octo_common.sitl_config import load_sitl
from sim_bridge.offline import fly
from sim_bridge.sitl import free_port_offset

pytestmark = pytest.mark.lockstep


def port_offset() -> int:
    """An offset that makes every default SITL port free (random start, as test_sitl's)."""
    try:
        return free_port_offset(load_sitl(), start=int(np.random.default_rng().integers(
            1000, 8000)))
    except RuntimeError:
        pytest.skip("no free block of UDP ports")

LOST = """description: "hover at 2 m; rotors 1-4 fail at 1.5 s (no hover is left)"
duration_s: {duration}
setpoints:
  - {{t: 0.0, z: -2.0, rate: 2.0}}
profile: {profile}
seed: 1
faults:
  - {{t: 1.5, rotors: [1, 2, 3, 4], effectiveness: 0.0}}
"""


def fly_lost(tmp_path, profile: str, *runner: str) -> tuple[dict, dict]:
    """The lost flight through ``octo-sitl`` (``runner``: its pacing options): the metrics
    and the log, after the checks every runner must pass."""
    scenario = tmp_path / "lost.yaml"
    scenario.write_text(LOST.format(duration=4.0, profile=profile))
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--profile", profile, *runner, "--no-twin",
                          "--port-offset", str(port_offset()), "--tlog-dir", "",
                          "--log", str(tmp_path / "a.csv"), "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Traceback" not in out.stdout + out.stderr
    assert "vehicle lost: tilt" in out.stdout and "scenario ended: vehicle lost" in out.stdout
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["lost"] is True and m["lost_reason"].startswith("tilt")
    a = read_csv_log(tmp_path / "a.csv")
    cmd = np.column_stack([a[f"omega_cmd{i}"] for i in range(1, 9)])
    assert np.all(np.isfinite(cmd)) and np.all(cmd >= 0.0)
    return m, a


@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_a_lost_vehicle_ends_its_lockstep_flight_as_in_process(tmp_path, profile):
    m, a = fly_lost(tmp_path, profile, "--lockstep", "--speedup", "max")
    b = fly(load_scenario(str(tmp_path / "lost.yaml")), load_params(profile=profile))
    assert b.lost
    assert len(a["t"]) == len(b.log["t"]) < 4.0 * 400
    np.testing.assert_allclose(a["t"], b.log["t"], atol=1e-9)
    np.testing.assert_allclose(a["z"], b.log["z"], atol=1e-3)
    cmd = np.column_stack([a[f"omega_cmd{i}"] for i in range(1, 9)])
    if profile == "realistic":                    # a ground: motors off until it is down
        after = a["t"] > b.loss.t + 1e-9
        assert np.any(after) and np.all(cmd[after] == 0.0)
        assert b.impact_speed is not None and a["z"][-1] > -0.5
        # the simulator says the impact; octo-sitl reports it as the in-process runner does
        assert m["impact_speed_mps"] == pytest.approx(b.impact_speed, abs=1e-3)
    else:
        assert a["t"][-1] == pytest.approx(b.loss.t)


@pytest.mark.realtime
@pytest.mark.parametrize("profile", ["paper", "realistic"])
def test_a_lost_vehicle_ends_its_real_time_flight(tmp_path, profile):
    """Real time: the loop's own clock, the simulator free-running.  The vehicle is lost
    as in process (0.15 s after the failure); without a ground the flight ends there,
    with one the motors stay off until the vehicle is down."""
    m, a = fly_lost(tmp_path, profile)
    b = fly(load_scenario(str(tmp_path / "lost.yaml")), load_params(profile=profile))
    assert b.lost
    if profile == "realistic":
        cmd = np.column_stack([a[f"omega_cmd{i}"] for i in range(1, 9)])
        after = a["t"] > b.loss.t + 0.05
        assert np.any(after) and np.all(cmd[after] == 0.0)
        assert a["z"][-1] > -0.5 and m["impact_speed_mps"] is not None
        assert m["impact_speed_mps"] == pytest.approx(b.impact_speed, rel=0.1)
    else:
        assert a["t"][-1] == pytest.approx(b.loss.t, abs=0.05)
