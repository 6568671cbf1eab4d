"""The flight-controller process: its modules, wired together.

One module, one job (as PX4 divides its flight stack):

- :mod:`autopilot.simulator_link`: HIL in and out, freshness, restart detection;
- :mod:`autopilot.estimator`: the state flown on (the truth, or the EKF on the sensor
  samples the simulator link hands over);
- :mod:`autopilot.commander`: arming and pre-arm checks, modes, failsafes, landed state,
  health; it owns the :mod:`autopilot.navigator`;
- :mod:`autopilot.flight_control`: the paper's core (:mod:`autopilot.control`) on the
  states, the CSV log;
- :mod:`autopilot.failure_injection`: MAV_CMD_INJECT_FAILURE and the FDI's estimates;
- :mod:`autopilot.mavlink_server` with :mod:`autopilot.gcs_links` (sockets, input budget,
  tlog), :mod:`autopilot.gcs_signing`, :mod:`autopilot.parameter_server`,
  :mod:`autopilot.mission` and :mod:`autopilot.streams`: the ground stations' side;
- :mod:`autopilot.battery`: the simulated pack and its warning levels;
- :mod:`autopilot.loop`: the fixed-rate and lockstep schedulers, the order of the modules
  in a period, and the timing statistics;
- :mod:`autopilot.notices`: stdout lines and STATUSTEXTs for all of them.

:class:`FlightController` builds them from the parameters, connects the few callbacks
between them (a restarted simulator, a simulator's answer, a parameter change, the
mission's progress), composes the vehicle's snapshot for the telemetry, and runs the
loop.  It owns nothing else.
"""

from __future__ import annotations

import gc
import json
import signal
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry
from autopilot.battery import FlightBattery
from autopilot.commander import Commander
from autopilot.estimator import Estimator
from autopilot.failure_injection import FailureInjection
from autopilot.flight_control import FDI_W_NAMES, FlightControl
from autopilot.gcs_links import GcsLinks
from autopilot.gcs_signing import GcsSigning
from autopilot.loop import ControlLoop, LoopModules
from autopilot.mavlink_server import MavlinkServer
from autopilot.mission import MissionServer
from autopilot.notices import Notices
from autopilot.parameter_server import ParameterServer
from autopilot.parameters import ParameterTable
from autopilot.simulator_link import SimulatorLink
from autopilot.status_report import StatusReport
from autopilot.streams import Streams, VehicleView
from octo_common import hil, modes, signing
from octo_common.flight_log import AUTHORITY_NAMES
from octo_common.params import Params
from octo_common.scenario import Scenario
from octo_common.sitl_config import SitlParams
from octo_common.status_line import StatusValues

ZERO_COMMAND = (0.0,) * 8
#: The estimator's status in the telemetry may be this old (s): SYS_STATUS and
#: ESTIMATOR_STATUS go at 1 Hz, and a status costs as much as a filter step.
TELEMETRY_STATUS_AGE_S = 0.05


class FlightController:
    def __init__(self, params: Params, sitl: SitlParams, *, scenario: Scenario | None = None,
                 lockstep: bool = False, sim_endpoint: tuple[str, int] | None = None,
                 gcs_ports: list[tuple[int, str, int]] | None = None, bind: str = "127.0.0.1",
                 log_path: str | None = None, stats_path: str | None = None,
                 duration_s: float | None = None, sim_local_port: int = 0,
                 param_file: str | Path | None = None, tlog_dir: str | Path | None = None,
                 parameters: ParameterTable | None = None, out=print,
                 signing_key_file: str | Path | None = None,
                 signing_trusted_port: int | None = None, signing_strict: bool = False,
                 sim_signing_key: bytes | None = None, status: str = "off"):
        self.sitl = sitl
        self.status = StatusReport(status, self.status_values)
        if status == "tty":
            out = self.status.out
        self.lockstep = lockstep
        self.stats_path = stats_path
        self._boot = time.monotonic()
        ids = (sitl.system_id, sitl.component_id)
        self.home = hil.Home(sitl.home_lat_deg, sitl.home_lon_deg, sitl.home_alt_m)
        self.notices = notices = Notices(out)
        self.parameters = table = parameters if parameters is not None \
            else ParameterTable(params, sitl)
        ports = gcs_ports if gcs_ports is not None else [
            (link.local_port, link.remote.host, link.remote.port) for link in sitl.gcs_links]
        self.gcs = GcsLinks(ports, bind, *ids, params.controller.period_s, notices, tlog_dir)
        notices.connect(self.gcs.send_statustext)
        self.signing = GcsSigning(self.gcs.links, notices, signing_key_file,
                                  signing_trusted_port, signing_strict, *ids)
        self.param_server = ParameterServer(table, notices, self.gcs.send_all,
                                            lambda: self.commander.armed, param_file)
        self.sim_link = SimulatorLink(
            sim_endpoint or (sitl.sim.host, sitl.sim.port), bind, sim_local_port, *ids,
            (sitl.sim_system_id, sitl.sim_component_id), self.home, params.vehicle.omega_max,
            sitl.link_timeout_s, lockstep, sim_signing_key,
            signing.timestamp_at(time.time()) if sim_signing_key is not None else 0)
        self.estimator = Estimator(params, self.home, lambda: self.sim_link.sample)
        self.sim_link.sensors = self.estimator.active
        self.control = FlightControl(params, table, notices, log_path,
                                     log_estimate=self.estimator.active)
        self.battery = FlightBattery(params.vehicle, table)
        self.commander = Commander(notices, table, self.home, self.sim_link, self.control,
                                   self.gcs, scenario, duration_s, lockstep,
                                   self.control.hover_speed, estimator=self.estimator)
        self.failures = FailureInjection(notices, table, self.control, self._forward,
                                         sensors=self.estimator.active)
        self.missions = MissionServer(*ids)
        self.streams = Streams({"HEARTBEAT": sitl.heartbeat_hz, "STATS": sitl.stats_hz,
                                **sitl.stream_hz}, sitl.system_id, VehicleView(
            self.snapshot, self._heartbeat, lambda: self.server.mission_current(),
            lambda: self.loop.statistics(), self._estimates, self._boot_ms))
        self.server = MavlinkServer(*ids, self.gcs, self.signing, notices, self.commander,
                                    self.param_server, self.missions, self.streams,
                                    self.failures, self.home, self._forward,
                                    self.reset_vehicle)
        self.loop = ControlLoop(
            LoopModules(self.sim_link, self.commander, self.battery, self.control,
                        self.failures, self.server, self.streams, self.gcs, notices,
                        self.status, self.estimator),
            params.controller.period_s, sitl.spin_s, lockstep, sitl.lockstep_spin_s,
            sitl.lockstep_resend_s)
        # the callbacks between modules
        self.sim_link.on_restart = self._simulator_restarted
        self.sim_link.on_answer = lambda result: self.server.forwarded_results([result])
        self.param_server.on_change = self._parameter_changed
        self.failures.publish_parameter = self.param_server.publish
        self.commander.mission_progress = self.server.mission_progress
        self.streams.on_heartbeat = self.signing.tick

    # ------------------------------------------------------------ wiring
    def _forward(self, command: int, params: tuple, context: dict) -> bool:
        """Forward a command to the simulator (False: the link is down)."""
        if not self.sim_link.link_ok:
            return False
        self.sim_link.forward(mavlink.MAVLink_command_long_message(
            self.sitl.sim_system_id, self.sitl.sim_component_id, command, 0, *params), context)
        return True

    def _parameter_changed(self, name: str, apply: str) -> None:
        if name in ("FDI_RESET", "FDI_MODE") or name in FDI_W_NAMES:
            self.failures.parameter_changed(name)
        if apply == "immediate":
            self.control.parameters_changed()
            self.commander.parameters_changed()
            self.battery.set_tuning(self.parameters)

    def _simulator_restarted(self) -> None:
        self.commander.simulator_restarted()
        self.reset_vehicle("simulator restarted: the vehicle is back at its start",
                           keep_aborted=True)

    def reset_vehicle(self, text: str = "rebooted: the simulation is back at its start",
                      keep_aborted: bool = False) -> None:
        """The vehicle starts afresh (a reboot, a restarted simulator): no state in hand,
        a new navigator with the same mission, the FDI and the battery reset."""
        self.sim_link.forget_state()
        if self.estimator.active:
            self.estimator.reset()
        self.control.forget_measurements()
        self.commander.reset(keep_aborted)
        self.missions.current = 0
        self.failures.reset()
        self.failures.forget_injections()
        self.battery.reset()
        self.notices.say(text)

    # ---------------------------------------------------------- telemetry
    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF

    def _heartbeat(self):
        hb = self.commander.heartbeat(self.battery.level)
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_OCTOROTOR,
                                                 mavlink.MAV_AUTOPILOT_PX4, hb.base_mode,
                                                 hb.custom_mode, hb.system_status, 3)

    def _estimates(self) -> tuple:
        f, c = self.failures, self.commander
        t_flight = c.vehicle_time() if c.armed and self.sim_link.sample is not None else None
        return f.w, f.authority, f.saturated, f.mode, f.spin_rate, t_flight

    def snapshot(self) -> telemetry.VehicleSnapshot:
        """The vehicle as the telemetry builders see it now (the state: the estimator's)."""
        s = self.estimator.sample
        c = self.commander
        hb = c.heartbeat(self.battery.level)
        omega_max = self.sim_link.omega_max
        cmd = self.sim_link.last_command if c.armed else ZERO_COMMAND
        throttle = (sum(w * w for w in cmd) / 8.0) ** 0.5 / omega_max
        return telemetry.VehicleSnapshot(
            time_boot_ms=self._boot_ms(), time_usec=s.time_usec if s else 0,
            state=s.state if s else (float("nan"),) * 12, omega_cmd=cmd, omega_max=omega_max,
            home=self.home, home_ned=c.home_ned() or (0.0, 0.0, 0.0),
            omega_measured=s.omega if s else None, armed=c.armed, custom_mode=hb.custom_mode,
            system_status=hb.system_status, landed_state=c.landed_state(),
            link_ok=self.sim_link.has_state, battery=self.battery.state,
            battery_charge_state=self.battery.level, throttle=throttle,
            prearm_ok=c.armed or c.arming_refusal() is None,
            takeoff_height_m=self.parameters.get("MIS_TAKEOFF_ALT"), load=self.loop.load(),
            estimator=self.estimator.status(TELEMETRY_STATUS_AGE_S),
            sensors=self.estimator.sensor_report(TELEMETRY_STATUS_AGE_S))

    def status_values(self) -> StatusValues:
        """The live status line's values."""
        c, s = self.commander, self.estimator.sample
        mode = modes.from_custom_mode(c.heartbeat(self.battery.level).custom_mode)
        home = c.home_ned() or (0.0, 0.0, 0.0)
        flying = c.armed and s is not None
        return StatusValues(
            flight_time_s=c.vehicle_time() if flying else None,
            mode=mode.name if mode else None, armed=c.armed,
            altitude_m=home[2] - s.state[2] if s else None,
            north_m=s.state[0] if s else None, east_m=s.state[1] if s else None,
            rotor_health=self.failures.levels,
            authority=AUTHORITY_NAMES[int(self.failures.authority)],
            missed_periods=None if self.lockstep else self.loop.scheduler.missed,
            lockstep=self.lockstep)

    # ------------------------------------------------------------------ run
    def run(self) -> int:
        def stop(signum, frame):
            self.loop.running = False
        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)
        mode = "lockstep" if self.lockstep else "real time"
        host, port = self.sim_link.address
        self.notices.line(f"{self.control.params.controller.rate_hz:g} Hz {mode}, simulator "
                          f"{host}:{port} (from port {self.sim_link.local_port}), GCS links "
                          f"{self.gcs.describe()}")
        gc.collect()
        gc.freeze()
        # another thread (the log writer) must hand the GIL back quickly
        sys.setswitchinterval(0.0002)
        try:
            self.loop.run()
        finally:
            if self.sim_link.sample is not None:
                self.sim_link.send_controls(ZERO_COMMAND, False)
            self.control.close()
            self.gcs.close_tlog()
            self.status.close()
            self.write_stats()
        return 0

    def stats(self) -> dict:
        loop = self.loop.stats()
        return {
            "mode": "lockstep" if self.lockstep else "realtime",
            "loop_rate_hz": self.control.params.controller.rate_hz,
            "cycles": loop["cycles"],
            "armed_cycles": self.control.armed_cycles,
            "period_error_us": loop["period_error_us"],
            "spin_us": loop["spin_us"],
            "compute_us": loop["compute_us"],
            "missed_periods": loop["missed_periods"],
            "missed_by_overrun": loop["missed_by_overrun"],
            "missed_by_host_stall": loop["missed_by_host_stall"],
            "host_stalls_late_us": loop["host_stalls_late_us"],
            "compute_cpu_us": loop["compute_cpu_us"],
            "phases_us": loop["phases_us"],
            "state_to_command_us": loop["state_to_command_us"],
            "sim_link": self.sim_link.stats(),
            "estimator": self.estimator.stats(),
            "gcs_links": self.gcs.stats(),
            "gcs_commands": self.server.commands_served,
            "handler_errors": self.gcs.handler_errors,
            "gcs_input": dict(self.gcs.input_counters),
            "signing": self.signing.stats(),
            "param_sets": dict(self.param_server.sets),
            "log_rows_dropped": self.control.log_rows_dropped,
            "finished": self.commander.finished,
            "finished_at_s": self.commander.finished_at_s,
            "aborted": self.commander.aborted,
        }

    def write_stats(self) -> None:
        if self.stats_path:
            Path(self.stats_path).write_text(json.dumps(self.stats(), indent=2) + "\n")
