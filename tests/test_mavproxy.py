"""MAVProxy (the real client, from the package index) against a running octo-autopilot."""

import shutil
import subprocess
import threading
import time

import pytest
from conftest import free_udp_ports, start_autopilot, start_sim

from autopilot.config import load_params, load_sitl
from autopilot.parameters import ParameterTable

MAVPROXY = shutil.which("mavproxy.py")
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="mavproxy is not installed "
                                "(pip install mavproxy; it is in the test extra)")


def test_mavproxy_sees_the_vehicle_and_fetches_every_parameter(procs, tmp_path):
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    start_sim(procs, sim_port)
    start_autopilot(procs, sim_port, gcs_local, gcs_remote)
    mp = subprocess.Popen([MAVPROXY, f"--master=udpin:127.0.0.1:{gcs_remote}", "--daemon",
                           "--non-interactive"], cwd=tmp_path, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(mp.stdout.readline, "")),
                              daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not any("Received" in x and "parameters" in x
                                                 for x in lines):
            time.sleep(0.1)
        out = "".join(lines)
        assert "Detected vehicle 1:1" in out, out
        assert "Mode POSCTL" in out, out
        count = ParameterTable(load_params(), load_sitl()).count
        assert f"Received {count} parameters" in out, out
    finally:
        mp.kill()
        mp.wait()
