"""MAVSDK (4.x, as in tests/test_mavsdk.py) on a vehicle that flies on its EKF (profile
realistic_ekf, octo-sim and octo-autopilot in lockstep): its health plugin says
``is_global_position_ok`` / ``is_local_position_ok`` honestly (false until the estimator
has converged, true then, false again after a GPS loss), its telemetry is the estimate,
and its failure plugin's GPS OFF in hover ends with the vehicle landed and disarmed
within 3 m of where the GPS was lost.  One vehicle, one test, one flight: the
estimator's convergence from rest takes about 20 s of simulated time."""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal

import pytest
from conftest import free_udp_ports, start_autopilot, start_sim
from test_mavsdk import MAVSDK_MISSING, bounded, describe, wait_until
from test_sitl_ekf import SENSOR_FAILURE

from octo_common.flight_log import read_csv_log

if MAVSDK_MISSING is None:
    import mavsdk
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
    from mavsdk.asyncio.plugins.telemetry import FixType, LandedState, TelemetryAsync

pytestmark = pytest.mark.skipif(
    MAVSDK_MISSING is not None,
    reason=f"MAVSDK's native binding is not usable here: {MAVSDK_MISSING}")

PROFILE_ARGS = ("--profile", "realistic_ekf", "--lockstep")


class Context:
    def __init__(self, sim, fc):
        self.sim, self.fc, self.log = sim, fc, []

    def context(self):
        sim = self.sim.lines[-10:] if self.sim is not None else ["(not started)"]
        return ("\n--- octo-sim:\n" + "\n".join(sim)
                + "\n--- octo-autopilot:\n" + "\n".join(self.fc.lines[-25:])
                + "\n--- MAVSDK:\n" + "\n".join(self.log[-25:]))


def test_health_is_honest_and_a_gps_loss_by_the_failure_plugin_lands(procs, tmp_path):
    # the controller first: MAVSDK sees it before the simulator runs (in lockstep at full
    # speed the estimator can converge in less time than MAVSDK takes to start), then
    # the simulator, and the estimator aligns on its sensors
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    log = tmp_path / "fc.csv"
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, *PROFILE_ARGS,
                         "--log", str(log), "--tlog-dir", "")
    ctx = Context(None, fc)

    def keep(level, message, file, line):
        ctx.log.append(f"{level.name} {message} ({file}:{line})")
        return False

    mavsdk.log_subscribe(keep)
    try:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    except Exception as e:
        pytest.skip(f"MAVSDK cannot start here: {type(e).__name__}: {e}")
    plugins = []

    async def fly():
        await sdk.add_any_connection(f"udpin://127.0.0.1:{gcs_remote}")
        system = await sdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "no autopilot discovered" + ctx.context()
        tel, action, failure = TelemetryAsync(system), ActionAsync(system), FailureAsync(system)
        plugins.extend((tel, action, failure))
        # before the estimator has converged: no position to trust, not armable
        health = await wait_until(tel.health, lambda h: True, 10.0, "health", ctx)
        assert not health.is_global_position_ok and not health.is_local_position_ok, \
            describe(health)
        assert not health.is_armable, describe(health)
        ctx.sim = start_sim(procs, sim_port, *PROFILE_ARGS, "--speedup", "max")
        assert fc.wait_for("simulator link up", 15.0), fc.output()
        health = await wait_until(
            tel.health, lambda h: h.is_global_position_ok and h.is_local_position_ok
            and h.is_armable, 240.0, "the estimator converged", ctx)
        assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
        gps = await bounded(tel.gps_info(), 5.0, "gps_info")
        assert gps.fix_type == FixType.FIX_3D and gps.num_satellites == 10, describe(gps)
        # the estimate, not the truth (which rests at exactly 0, 0, 0, level)
        ned = await bounded(tel.position_velocity_ned(), 5.0, "position_velocity_ned")
        assert ned.position.north_m != 0.0 and math.hypot(ned.position.north_m,
                                                          ned.position.east_m) < 0.5
        att = await bounded(tel.attitude_euler(), 5.0, "attitude_euler")
        assert att.roll_deg != 0.0 and abs(att.roll_deg) < 2.0, describe(att)
        await bounded(action.arm(), 10.0, "arm")
        await bounded(action.takeoff(), 10.0, "takeoff")
        await wait_until(tel.position, lambda p: p.relative_altitude_m > 2.3, 120.0,
                         "at the takeoff altitude", ctx)
        await bounded(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 10.0,
                      "inject gps off")
        assert ctx.sim.wait_for("sensor failure by command", 5.0), ctx.context()
        health = await wait_until(
            tel.health, lambda h: not h.is_global_position_ok and not h.is_local_position_ok,
            30.0, "the position reported lost", ctx)
        gps = await wait_until(tel.gps_info, lambda g: g.fix_type == FixType.NO_GPS, 30.0,
                               "no GPS fix", ctx)
        await wait_until(tel.armed, lambda a: a is False, 180.0, "landed and disarmed", ctx)
        # EXTENDED_SYS_STATE streams at 1 Hz of wall time, apart from the HEARTBEAT
        # that said disarmed: the next one says on the ground
        await wait_until(tel.landed_state, lambda s: s == LandedState.ON_GROUND, 5.0,
                         "on the ground", ctx)

    try:
        asyncio.run(asyncio.wait_for(fly(), 600.0))
    finally:
        for plugin in plugins:
            plugin.destroy()
        sdk.destroy()
        with contextlib.suppress(Exception):
            mavsdk.log_unsubscribe()
    fc.stop()
    lost = SENSOR_FAILURE.search(ctx.sim.output())
    flight = read_csv_log(log)
    x, y = flight["x"][-1], flight["y"][-1]                       # the ground truth
    drift = math.hypot(x - float(lost.group(2)), y - float(lost.group(3)))
    print(f"GPS lost at N {lost.group(2)} E {lost.group(3)}; landed at N {x:.3f} E {y:.3f}:"
          f" {drift:.3f} m")
    assert drift <= 3.0 and flight["z"][-1] > -0.05
    for p in reversed(procs):
        p.stop(signal.SIGKILL)
