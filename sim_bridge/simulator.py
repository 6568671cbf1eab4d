"""The plant simulator process: the octorotor plant behind a MAVLink UDP link.

``octo-sim [run]`` flies :class:`sim_bridge.plant.OctorotorPlant` for a flight
controller on the other end of a UDP socket, with the message conventions of
:mod:`octo_common.hil` (``HIL_ACTUATOR_CONTROLS`` in; one datagram of
``HIL_STATE_QUATERNION`` + ``ODOMETRY`` + ``ESC_TELEMETRY_1_TO_4`` +
``ESC_TELEMETRY_5_TO_8`` out, and with a sensor profile the ``HIL_SENSOR`` /
``HIL_GPS`` of the samples due, see *Sensors*).  Every number comes from the parameter files:
identities, home, rates and timeouts from ``params/sitl.yaml`` (``sitl.`` below),
the control rate from ``controller.yaml``, the physics rate from the plant profile.

Link
    The simulator listens on ``sim_link.address:port`` (``--bind``, ``--port``) as
    system ``sim_link.system_id``, component ``sim_link.component_id``.  The
    controller's address is learned from the first valid ``HIL_ACTUATOR_CONTROLS``
    of system ``vehicle.system_id``, component ``vehicle.component_id``; from then
    on only that address is listened to, until it has sent no valid controls for
    ``sitl.motor_timeout_s``: then the next valid controls from another address are
    a new controller's (a controller started again binds another port; counted in
    ``reconnects``).  The sender and the size of a datagram are checked before it is
    parsed: another address's datagram (while the controller is heard) is not parsed,
    its frames found by their headers are counted (``foreign``), and a datagram longer
    than :data:`SIM_MAX_DATAGRAM` is not parsed either (``link.oversized``).  Frames of
    other types, systems,
    components or addresses are counted (``foreign``) and ignored; bytes that are
    not MAVLink are counted by the link (``link.garbage``); controls with unusable
    values (non-finite, outside 0..1) are counted (``invalid``); controls whose
    lockstep flag does not match the simulator's mode are counted
    (``mode_mismatch``, with one warning line).  Nothing received can stop the loop.
    Once the controller is known it gets a HEARTBEAT (``MAV_TYPE_GENERIC``,
    ``MAV_AUTOPILOT_INVALID``, ``MAV_STATE_ACTIVE``) at ``telemetry_hz.heartbeat``
    of wall time.

Plant and start
    The plant starts at the scenario's initial position (else the origin) with
    every rotor at the hover speed (``--start hover``; the default with a scenario or a
    profile without ground), or resting on the ground with the rotors stopped
    (``--start ground``; the default without a scenario on a profile with ground, for
    flights driven from a ground station), seeded with ``--seed``, else the scenario's
    seed, else ``plant.seed`` -- exactly as ``octo-sim offline``.  ``--twin`` flies
    the scenario's fault-free twin (same seed, no faults).  Simulation
    time is frozen at 0 until the first armed actuator command: the flight starts
    when the vehicle arms.  Until then the t = 0 state is sent every
    ``sitl.lockstep_resend_s`` so that the controller sees the link (both modes).
    With simulated sensors the clock runs instead while the vehicle is held at its
    start (see *Sensors*).

Sensors
    A profile whose estimator is ``ekf`` (``realistic_ekf``) simulates the sensors
    (:mod:`sim_bridge.sensor_link`): they are read on the plant at every instant the
    simulator has its state, and each state datagram carries the samples delivered
    since the previous one.  Before the vehicle arms, the vehicle is held at its start
    (the plant is not advanced) while time passes: in lockstep one control period per
    disarmed controls answering the state held, in real time on the physics deadlines
    from the controller's first controls; the held states repeat the rotor speeds
    measured at the start.  The controller's estimator converges on them, as a vehicle's
    does on the ground.  The flight (faults, ``--duration``) runs on the time since
    arming, as without sensors.

Faults
    ``--rotor-effectiveness ROTOR=W`` degrades a rotor from the start (ArduPilot's
    SIM_ENGINE_MUL).  ``MAV_CMD_INJECT_FAILURE`` from the controller (a COMMAND_LONG to
    the simulator's component) is applied at once and acknowledged with the simulation
    time it took effect (ms, ``result_param2``); so are the sensor failures (units gyro
    0, accel 1, mag 2, baro 3, gps 4, :func:`octo_common.failures.sensor_failure_of`)
    with simulated sensors, UNSUPPORTED without.  The scenario's faults are applied to
    the plant at the start of the first control period (lockstep) or physics step
    (real time) at or after their time, one line printed per fault.

State datagrams
    ``time_usec`` is the simulation time in integer microseconds.  The measured
    rotor speeds are drawn once per state (``plant.measured_rotor_speeds()``);
    a resend repeats the very bytes of the state, so that in lockstep the noise
    stream is that of the in-process runner.

Lockstep (``--lockstep``)
    The control period is ``1e6 / controller.rate_hz`` microseconds, which must be
    a whole number (400 Hz: 2500 us).  The simulator holds the state at
    ``t_k = k * period`` and flies exactly one period
    (``plant.advance(omega_cmd, period)``, the faults due at ``t_k`` first) when it
    receives lockstep controls with ``time_usec == t_k``; then it sends the state
    at ``t_{k+1}``.  Disarmed controls fly the period with every command 0.
    Controls for an older time are duplicates (``stale``): ignored, and when they
    answer ``t_{k-1}`` the current state is sent again (the answer may have
    crossed a resend).  Controls for a time not yet reached are counted
    (``future``).  With no controls for ``sitl.lockstep_resend_s`` of wall time
    the current state is sent again (``resends``).  ``--speedup X`` keeps
    simulation time from running ahead of X times the wall time since the start;
    ``max`` does not pace.  This is the sequence of ``octo-sim offline``: the same
    plant, the same faults at the same periods, the same measurement draws.

Real time (default)
    Physics steps of ``1 / plant.rate_hz`` on absolute deadlines of the monotonic
    clock from the start of the flight: step ``n`` is flown once ``(n + 1)`` step
    periods of wall time have passed, so simulation time never runs ahead of the
    wall clock and does not drift from it.  A late wake flies all the steps that
    are due, at most ``sitl.motor_timeout_s`` worth of them; a longer backlog is
    dropped and counted (``overruns``; the dropped steps in ``dropped_steps``).
    Each step flies the newest actuator command received (by ``time_usec``, and between
    two with the same ``time_usec`` by the MAVLink sequence number, modulo 256: a
    reordered older one, or a duplicate, is ``stale``), every command 0 while disarmed,
    and every command 0
    once no command has arrived for ``sitl.motor_timeout_s`` of wall time: the
    ESCs stop the motors (one line printed, ``motor_timeouts`` counted, another
    line when commands resume).  A state is sent every ``1 / sitl.state_rate_hz``
    of simulation time (at most one per wake after a catch-up).  Between
    deadlines the simulator sleeps; it never blocks on the socket.

Stopping
    SIGTERM or SIGINT stops the loop, as does reaching ``--duration`` of
    simulation time (exit status 0); so does a plant state that cannot be
    encoded any more, a diverged vehicle (exit status 1).  The counters are
    written to ``--stats-json`` and one summary line is printed.

Nothing in the loop grows with the flight: the counters are integers and the only
cached datagram is the current state's.

Owns: the plant's process: its link, its clock, the controller it serves.
Must not: import anything of the autopilot.
"""

from __future__ import annotations

import json
import math
import signal
import struct
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from octo_common import failures, hil, signing
from octo_common.loss import ground_contact_notice
from octo_common.mavlink_codec import HIL_ACTUATOR_CONTROLS, resign_frames
from octo_common.mavlink_udp import MavlinkUdp
from octo_common.params import Params
from octo_common.scenario import Scenario
from octo_common.sitl_config import SitlParams
from octo_common.timing import poll_readable
from sim_bridge.failure_commands import inject_failure
from sim_bridge.plant import N_ROTORS, OctorotorPlant
from sim_bridge.sensor_link import sensors_for
from sim_bridge.signal_wake import SignalWake

US_PER_S = 1_000_000
NS_PER_S = 1_000_000_000
#: A fault at ``t`` is due in the period starting at ``t_k`` when ``t <= t_k + this``
#: (the in-process runner's comparison).
FAULT_TIME_TOLERANCE_S = 1e-9
ZERO_COMMAND = (0.0,) * N_ROTORS


_CONTROLS_CODEC = {HIL_ACTUATOR_CONTROLS.id: HIL_ACTUATOR_CONTROLS}
#: A datagram longer than this is not parsed (counted as ``oversized``): the controller
#: sends one frame per datagram, and a MAVLink frame is at most 280 bytes; parsing 64 kB
#: of junk would cost pymavlink 13-20 ms.
SIM_MAX_DATAGRAM = 2048

def lockstep_period_us(rate_hz: float) -> int:
    """The control period in whole microseconds; ValueError if it is not whole."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"controller rate must be finite and > 0, got {rate_hz}")
    period_us = round(US_PER_S / rate_hz)
    if period_us < 1 or not math.isclose(period_us * rate_hz, US_PER_S, rel_tol=1e-12):
        raise ValueError(f"the control period at {rate_hz:g} Hz is not a whole number of "
                         f"microseconds ({US_PER_S / rate_hz:.6g} us)")
    return period_us


def sequence_is_newer(seq: int | None, than: int | None) -> bool:
    """Whether MAVLink sequence number ``seq`` comes after ``than``: 1..127 steps ahead
    modulo 256 (the 8-bit counter wraps).  Unknown numbers (None) do not order: True."""
    if seq is None or than is None:
        return True
    return 0 < (seq - than) % 256 < 128


@dataclass
class SimCounters:
    physics_steps: int = 0      # plant advances (a lockstep control period is one)
    sim_time_s: float = 0.0
    states_sent: int = 0        # distinct states, each with its own measurement
    resends: int = 0            # repeated transmissions of a state
    stale: int = 0              # controls older than the newest (real time) or t_k (lockstep)
    future: int = 0             # controls for a time not yet reached
    foreign: int = 0            # frames not from the controller or not actuator controls
    invalid: int = 0            # actuator controls with unusable values
    mode_mismatch: int = 0      # controls whose lockstep flag disagrees with the mode
    overruns: int = 0           # real time: backlogs too long to catch up, dropped
    dropped_steps: int = 0      # real time: physics steps dropped with them
    motor_timeouts: int = 0     # real time: episodes without actuator commands
    heartbeats_sent: int = 0
    receive_errors: int = 0     # socket errors on receive (not the datagram's fault)
    faults_applied: int = 0
    reconnects: int = 0         # a new controller taken after the old one fell silent


#: How the plant starts: resting on the ground with the rotors stopped, or hovering with
#: every rotor at the hover speed (the paper's start, and every scenario's).
START_CONDITIONS = ("ground", "hover")


class Simulator:
    """The simulator loop; :meth:`run` until stopped, or drive the small methods."""

    def __init__(self, params: Params, sitl: SitlParams, *, scenario: Scenario | None = None,
                 seed: int | None = None, bind: str | None = None, port: int | None = None,
                 lockstep: bool = False, speedup: float | None = 1.0,
                 duration_s: float | None = None, stats_json: str | Path | None = None,
                 start: str | None = None, rotor_effectiveness: dict | None = None,
                 clock_ns=time.monotonic_ns, sleep=time.sleep, out=None,
                 signing_key: bytes | None = None):
        self.params = params
        self.sitl = sitl
        self.scenario = scenario
        self.lockstep = bool(lockstep)
        self.speedup = speedup if self.lockstep else None
        self.duration_us = None if duration_s is None else round(duration_s * US_PER_S)
        self.stats_json = stats_json
        self.clock = clock_ns
        self.sleep = sleep
        self._out = out or (lambda line: print(line, flush=True))

        if seed is None:
            seed = scenario.seed if scenario is not None else params.plant.seed
        self.seed = seed
        position = scenario.initial_position if scenario is not None else (0.0, 0.0, 0.0)
        if start is None:
            start = "ground" if scenario is None and params.plant.ground else "hover"
        if start not in START_CONDITIONS:
            raise ValueError(f"start must be one of {START_CONDITIONS}, got {start!r}")
        if start == "ground" and not params.plant.ground:
            raise ValueError(f"profile {params.profile.name} has no ground to start on")
        self.start_condition = start
        self._initial_position = position
        self._rotor_effectiveness = dict(rotor_effectiveness or {})
        self.omega_max = float(params.vehicle.omega_max)
        self.home = hil.Home(sitl.home_lat_deg, sitl.home_lon_deg, sitl.home_alt_m)
        self.new_plant()

        # timing, all from the parameters
        self.rate_hz = float(params.plant.rate_hz)
        self.physics_dt = 1.0 / self.rate_hz
        if self.lockstep:
            self.period_us = lockstep_period_us(params.controller.rate_hz)
            self.period_s = params.controller.period_s
        else:
            self.period_us = None
            self.period_s = None
        self.resend_ns = round(sitl.lockstep_resend_s * NS_PER_S)
        self.heartbeat_ns = round(NS_PER_S / sitl.heartbeat_hz)
        self.motor_timeout_ns = round(sitl.motor_timeout_s * NS_PER_S)
        self.state_period_us = US_PER_S / sitl.state_rate_hz
        self.max_catchup = max(1, math.ceil(sitl.motor_timeout_s * self.rate_hz - 1e-9))

        self.link = MavlinkUdp((bind if bind is not None else sitl.sim.host,
                                sitl.sim.port if port is None else port),
                               None, sitl.sim_system_id, sitl.sim_component_id, name="sim")
        self.counters = SimCounters()
        if signing_key is not None:     # both ends sign, both take only signed frames
            self.link.sign_and_require(signing_key, signing.timestamp_at(time.time()))

        # flight state
        self.stopped = False
        self.exit_code = 0
        self.controller: tuple | None = None
        self.started = False
        self.start_ns: int | None = None
        self.steps = 0                       # plant advances since the start
        self.time_usec = 0                   # simulation time of the state held
        self.state_bytes: bytes | None = None
        self.last_send_ns: int | None = None
        self.next_heartbeat_ns: int | None = None
        self.command: hil.ActuatorCommand | None = None     # real time: newest received
        self.command_seq: int | None = None  # its MAVLink sequence number
        self.last_command_ns: int | None = None
        self.controller_heard_ns: int | None = None   # the last valid controls from it
        self.timed_out = False
        self.next_state_index = 1            # real time: next state at index * state period
        self.base_ns: int | None = None      # real time: deadline origin
        self.steps_since_base = 0
        self._mismatch_warned = False
        self._wall0_ns = self.clock()
        self._wake = SignalWake()

    def new_plant(self) -> None:
        """The plant at its start (the same seed: the same gusts and sensor noise again)."""
        self.plant = OctorotorPlant(
            self.params.plant_vehicle, self.params.plant, self.seed,
            initial_position=self._initial_position,
            initial_rotor_speed=0.0 if self.start_condition == "ground" else None)
        for rotor, w in sorted(self._rotor_effectiveness.items()):
            self.plant.set_effectiveness(rotor, w)      # the simulator's own degraded rotor
        self.pending_faults = list(self.scenario.faults) if self.scenario is not None else []
        # simulated sensors (a profile flying on the EKF), new with the plant
        self.sensors = sensors_for(self.params, self.home, self.seed)
        self._contact_said_t = None          # the plant's last ground contact, said
        self.start_usec = 0                  # simulation time at arming
        self.held_steps = 0                  # real time: physics steps held before arming
        self._held_omega = None              # the rotor speeds the held states report

    def reset(self, now_ns: int) -> None:
        """Back to the start, simulation time frozen at 0 until the next arming (the
        controller's MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): a second flight from the same
        initial state with the same disturbances."""
        self.new_plant()
        self.started = False
        self.start_ns = self.base_ns = None
        self.steps = self.steps_since_base = 0
        self.time_usec = 0
        self.state_bytes = None
        self.command = None
        self.last_command_ns = None
        self.timed_out = False
        self.next_state_index = 1
        if self.sensors is not None and not self.lockstep:
            self.base_ns = now_ns            # the held clock runs from here
        self.say("reset: back at the start, waiting for the vehicle to arm")
        self.send_state(now_ns)

    # ------------------------------------------------------------- helpers
    def say(self, line: str) -> None:
        self._out(line)

    def _say_ground_contact(self) -> None:
        """Say the plant's newest touch of the ground, once (``octo-sitl`` reads a lost
        vehicle's impact speed from it)."""
        t = self.plant.last_impact_t
        if t is not None and t != self._contact_said_t:
            self._contact_said_t = t
            self.say(ground_contact_notice(self.plant.last_impact_speed, t))

    @staticmethod
    def warn(line: str) -> None:
        print(f"warning: {line}", file=sys.stderr, flush=True)

    @property
    def address(self) -> tuple:
        return self.link.local

    @property
    def sim_time_s(self) -> float:
        return self.time_usec / US_PER_S

    def _period_start_s(self) -> float:
        """Simulation time at the start of the next plant advance, as the in-process
        runner computes it (``k * period``)."""
        return self.steps * (self.period_s if self.lockstep else self.physics_dt)

    def apply_due_faults(self, t: float) -> None:
        while self.pending_faults and self.pending_faults[0].t <= t + FAULT_TIME_TOLERANCE_S:
            fault = self.pending_faults.pop(0)
            self.plant.apply_fault(fault)
            self.counters.faults_applied += 1
            self.say(f"fault t={t:.3f} s: {failures.describe([fault])}")

    def stop(self, code: int = 0) -> None:
        self.stopped = True
        self.exit_code = max(self.exit_code, code)

    # ---------------------------------------------------------------- send
    def send_state(self, now_ns: int | None = None) -> None:
        """Measure, encode and send the state held (``time_usec``); cache its bytes."""
        plant = self.plant
        samples = ()
        if self.sensors is None:
            measured = plant.measured_rotor_speeds()
        else:
            measured = self._measure_with_sensors()
            self.sensors.sample(self.time_usec, plant)
            samples = self.sensors.take()
        try:
            data = hil.state_datagram(self.link.writer, self.time_usec, plant.state, measured,
                                      plant.specific_force_body(), self.home, samples)
        except (ValueError, OverflowError, struct.error) as exc:
            print(f"error: the plant state at t={self.sim_time_s:.3f} s cannot be encoded "
                  f"({exc}): the vehicle has diverged", file=sys.stderr, flush=True)
            self.stop(1)
            return
        self.state_bytes = data
        self.counters.states_sent += 1
        self.link.send_bytes(data)
        self.last_send_ns = self.clock() if now_ns is None else now_ns

    def _measure_with_sensors(self) -> tuple:
        """The rotor speeds of a state with simulated sensors: while the vehicle is held
        before arming, the ones measured on the first held state again (the plant does
        not move, and the noise stream stays that of the in-process runner)."""
        if self.started:
            return self.plant.measured_rotor_speeds()
        if self._held_omega is None:
            self._held_omega = self.plant.measured_rotor_speeds()
        return self._held_omega

    def resend_state(self, now_ns: int | None = None) -> None:
        """Send the cached bytes of the state held again (no new measurement)."""
        if self.state_bytes is None:
            self.send_state(now_ns)
            return
        self.counters.resends += 1
        if self.link.writer.key is not None:      # signed: a fresh signature, not a replay
            self.state_bytes = resign_frames(self.state_bytes, self.link.writer)
        self.link.send_bytes(self.state_bytes)
        self.last_send_ns = self.clock() if now_ns is None else now_ns

    def send_heartbeat(self, now_ns: int) -> None:
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3)
        self.link.send(hb)
        self.counters.heartbeats_sent += 1
        self.next_heartbeat_ns = now_ns + self.heartbeat_ns

    def service_timers(self, now_ns: int) -> None:
        """Heartbeat, and the resend of a state nobody answered (lockstep, or before the
        start in either mode)."""
        if self.controller is None:
            return
        if self.next_heartbeat_ns is not None and now_ns >= self.next_heartbeat_ns:
            self.send_heartbeat(now_ns)
        if (self.lockstep or not self.started) and self.last_send_ns is not None \
                and now_ns - self.last_send_ns >= self.resend_ns:
            self.resend_state(now_ns)

    # ------------------------------------------------------------- receive
    def handle_datagrams(self, now_ns: int | None = None) -> int:
        """Drain the socket and act on every message; returns the datagrams read."""
        try:
            datagrams = self.link.receive_datagrams()
        except OSError:
            self.counters.receive_errors += 1
            return 0
        for data, addr in datagrams:
            now = self.clock() if now_ns is None else now_ns
            if self.controller is not None and addr != self.controller \
                    and not self._controller_silent(now):
                # a stranger's: not parsed; its frames are counted as they would be
                self.counters.foreign += len(self.link.account_unparsed(data))
                continue
            if len(data) > SIM_MAX_DATAGRAM:
                self.link.counters.oversized += 1
                continue
            frames, msgs = self.link.parse_datagram_fast(data, _CONTROLS_CODEC)
            received = [(f.msgid, f.src_system, f.src_component, f.fields, f.seq)
                        for f in frames]
            received += [(m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(), m,
                          m.get_seq()) for m in msgs]
            for msgid, src_system, src_component, fields, seq in received:
                if self.stopped:
                    return len(datagrams)
                self.handle_message(msgid, src_system, src_component, fields, addr,
                                    self.clock() if now_ns is None else now_ns, seq)
        return len(datagrams)

    def handle_message(self, msgid: int, src_system: int, src_component: int, fields,
                       addr: tuple, now_ns: int, seq: int | None = None) -> None:
        """Act on one message: ``fields`` is a mapping of the lean codec or a pymavlink
        message object; ``seq`` its MAVLink sequence number (None: unknown)."""
        c = self.counters
        sitl = self.sitl
        if msgid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG and self.controller is not None \
                and addr == self.controller and src_system == sitl.system_id \
                and src_component == sitl.component_id and not isinstance(fields, dict):
            self.handle_command(fields, now_ns)
            return
        if msgid != mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS \
                or src_system != sitl.system_id \
                or src_component != sitl.component_id \
                or (self.controller is not None and addr != self.controller
                    and not self._controller_silent(now_ns)):
            c.foreign += 1
            return
        try:
            if isinstance(fields, dict):
                cmd = hil.decode_actuator_fields(fields, self.omega_max)
            else:
                cmd = hil.decode_actuator_controls(fields, self.omega_max)
        except Exception:       # a hostile frame must never stop the loop
            cmd = None
        if cmd is None:
            c.invalid += 1
            return
        if self.controller is None:
            self.connect(addr, now_ns)
        elif addr != self.controller:            # the old one fell silent: a new controller
            self.counters.reconnects += 1
            self.command = None
            self.connect(addr, now_ns)
        self.controller_heard_ns = now_ns
        if cmd.lockstep != self.lockstep:
            c.mode_mismatch += 1
            if not self._mismatch_warned:
                self._mismatch_warned = True
                self.warn("actuator controls " + (
                    "without the lockstep flag; the simulator runs in lockstep"
                    if self.lockstep else
                    "carry the lockstep flag; the simulator runs in real time (--lockstep)")
                    + ": ignored")
            return
        if self.lockstep:
            self.command_lockstep(cmd, now_ns)
        else:
            self.command_realtime(cmd, now_ns, seq)

    def handle_command(self, msg, now_ns: int) -> None:
        """A COMMAND_LONG from the controller: MAV_CMD_INJECT_FAILURE is applied at once
        (:mod:`sim_bridge.failure_commands`); the COMMAND_ACK carries the simulation time
        it took effect (ms, ``result_param2``).  MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        (param1 1) resets the simulation while disarmed.  Other commands: UNSUPPORTED."""
        if msg.target_system != self.sitl.sim_system_id or \
                msg.target_component != self.sitl.sim_component_id:
            self.counters.foreign += 1
            return
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if msg.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and msg.param1 == 1:
            if self.started and self.command is not None and self.command.armed:
                result = mavlink.MAV_RESULT_DENIED        # never under a flying vehicle
            else:
                self.reset(now_ns)
                result = mavlink.MAV_RESULT_ACCEPTED
        elif msg.command == mavlink.MAV_CMD_INJECT_FAILURE:
            outcome = inject_failure((msg.param1, msg.param2, msg.param3, msg.param4),
                                     self.time_usec / US_PER_S, self.plant, self.sensors,
                                     self.params.profile.name)
            self.counters.faults_applied += outcome.faults_applied
            if outcome.warned:
                self.warn(outcome.warned)
            if outcome.said:
                self.say(outcome.said)
            result = outcome.result
        self.link.send(mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, int(self.time_usec // 1000) & 0x7FFFFFFF,
            self.sitl.system_id, self.sitl.component_id))

    def _controller_silent(self, now_ns: int) -> bool:
        """True when the connected controller has sent no actuator command for the motor
        timeout: controls from another address are then taken as a new controller's (a
        controller started again binds another port)."""
        return self.controller_heard_ns is None or \
            now_ns - self.controller_heard_ns >= self.motor_timeout_ns

    def connect(self, addr: tuple, now_ns: int) -> None:
        self.controller = addr
        self.link.remote = addr
        self.say(f"controller connected from {addr[0]}:{addr[1]}")
        self.send_heartbeat(now_ns)
        self.resend_state(now_ns)           # the t = 0 state, measured now if not yet
        if self.sensors is not None and not self.lockstep and not self.started \
                and self.base_ns is None:
            self.base_ns = now_ns           # real time: the held clock runs from here
            self.steps_since_base = 0

    def start(self, now_ns: int) -> None:
        """The vehicle armed: simulation time runs from here."""
        self.started = True
        self.start_ns = now_ns
        self.start_usec = self.time_usec     # 0 unless sensors ran while held
        self.base_ns = now_ns
        self.steps_since_base = 0
        self.say("armed: the flight starts" + (
            f" at t={self.time_usec / US_PER_S:.3f} s" if self.start_usec else ""))

    # ------------------------------------------------------------ lockstep
    def command_lockstep(self, cmd: hil.ActuatorCommand, now_ns: int) -> None:
        if cmd.time_usec == self.time_usec:
            if not self.started:
                if not cmd.armed:
                    if self.sensors is not None:
                        self.hold_lockstep(now_ns)   # the sensors run, the vehicle waits
                    return                  # on the ground, waiting to arm
                self.start(now_ns)
            self.step_lockstep(cmd)
        elif cmd.time_usec < self.time_usec:
            self.counters.stale += 1
            if cmd.time_usec == self.time_usec - self.period_us:
                self.resend_state(now_ns)
        else:
            self.counters.future += 1

    def step_lockstep(self, cmd: hil.ActuatorCommand) -> None:
        """Fly one control period with ``cmd`` and send the state at its end."""
        next_us = self.time_usec + self.period_us
        if self.speedup is not None:
            due_ns = self.start_ns + round((next_us - self.start_usec) * 1000 / self.speedup)
            wait_ns = due_ns - self.clock()
            if wait_ns > 0:
                self.sleep(wait_ns / NS_PER_S)
        self.apply_due_faults(self._period_start_s())
        self.plant.advance(cmd.omega_cmd if cmd.armed else ZERO_COMMAND, self.period_s)
        self._say_ground_contact()
        self.steps += 1
        self.counters.physics_steps += 1
        self.time_usec = self.start_usec + self.steps * self.period_us
        self.send_state()
        if self.duration_us is not None and self.time_usec - self.start_usec >= self.duration_us:
            self.stop(0)

    def hold_lockstep(self, now_ns: int) -> None:
        """Before arming, with simulated sensors: one control period passes with the
        vehicle held at its start (the plant is not advanced), and the state at its end
        goes out with the samples of that instant."""
        next_us = self.time_usec + self.period_us
        if self.speedup is not None:
            if self.start_ns is None:        # pace the held periods from the first one
                self.start_ns = now_ns - round(self.time_usec * 1000 / self.speedup)
            due_ns = self.start_ns + round(next_us * 1000 / self.speedup)
            wait_ns = due_ns - self.clock()
            if wait_ns > 0:
                self.sleep(wait_ns / NS_PER_S)
        self.time_usec = next_us
        self.send_state()

    # ----------------------------------------------------------- real time
    def command_realtime(self, cmd: hil.ActuatorCommand, now_ns: int,
                         seq: int | None = None) -> None:
        if cmd.time_usec > self.time_usec:
            # a state not sent yet (a command from before a reset): it cannot be an answer
            self.counters.future += 1
            return
        if self.command is not None and (
                cmd.time_usec < self.command.time_usec
                or cmd.time_usec == self.command.time_usec
                and not sequence_is_newer(seq, self.command_seq)):
            self.counters.stale += 1
            return
        self.command = cmd
        self.command_seq = seq
        self.last_command_ns = now_ns
        if self.timed_out:
            self.timed_out = False
            self.say("actuator commands resumed")
        if not self.started and cmd.armed:
            self.start(now_ns)

    def realtime_command(self, now_ns: int) -> tuple:
        """The rotor commands the ESCs apply now."""
        if self.command is None:
            return ZERO_COMMAND
        if now_ns - self.last_command_ns >= self.motor_timeout_ns:
            if not self.timed_out:
                self.timed_out = True
                self.counters.motor_timeouts += 1
                self.say(f"motor timeout: no actuator commands for "
                         f"{self.sitl.motor_timeout_s:.2f} s, motors stopped")
            return ZERO_COMMAND
        return self.command.omega_cmd if self.command.armed else ZERO_COMMAND

    def step_realtime(self, now_ns: int) -> int:
        """Fly the physics steps due by ``now_ns`` and send the state if one is due;
        returns the steps flown."""
        holding = not self.started
        if holding and not self._held_clock_runs():
            return 0
        target = (now_ns - self.base_ns) * self.rate_hz // NS_PER_S
        due = int(target) - self.steps_since_base
        if due <= 0:
            return 0
        rebase = due > self.max_catchup
        if rebase:
            self.counters.overruns += 1
            self.counters.dropped_steps += due - self.max_catchup
            due = self.max_catchup
        if self.duration_us is not None and not holding:   # no step beyond the end
            due = min(due, math.ceil(self.duration_us * self.rate_hz / US_PER_S - 1e-9)
                      - self.steps)
        if holding:
            self._hold_realtime(due)
        else:
            omega = self.realtime_command(now_ns)
            sensors = self.sensors
            for _ in range(due):
                self.apply_due_faults(self._period_start_s())
                self.plant.advance(omega, self.physics_dt)
                self.steps += 1
                if sensors is not None:
                    sensors.sample(self._realtime_usec(), self.plant)
            self._say_ground_contact()
            self.counters.physics_steps += due
        self.steps_since_base += due
        if rebase:
            self.base_ns = now_ns
            self.steps_since_base = 0
        self.time_usec = self._realtime_usec()
        if self.time_usec >= round(self.next_state_index * self.state_period_us):
            self.send_state(now_ns)
            self.next_state_index = math.floor(self.time_usec / self.state_period_us + 1e-9) + 1
        if self.duration_us is not None and self.time_usec >= self.duration_us:
            self.stop(0)
        return due

    def _realtime_usec(self) -> int:
        """Real time: the simulation time of the physics steps flown (or held) so far."""
        if not self.started:
            return round(self.held_steps * US_PER_S / self.rate_hz)
        return self.start_usec + round(self.steps * US_PER_S / self.rate_hz)

    def _held_clock_runs(self) -> bool:
        """Real time, before arming: the clock runs with simulated sensors once the
        controller is known."""
        return self.sensors is not None and self.base_ns is not None and not self.lockstep

    def _hold_realtime(self, due: int) -> None:
        """``due`` physics steps pass with the vehicle held at its start (before arming,
        with simulated sensors): the sensors are read at each."""
        for _ in range(due):
            self.held_steps += 1
            self.sensors.sample(self._realtime_usec(), self.plant)

    def next_deadline_ns(self) -> int:
        """Real time: when the next physics step falls due."""
        return self.base_ns + math.ceil((self.steps_since_base + 1) * NS_PER_S / self.rate_hz)

    # ---------------------------------------------------------------- loop
    def _wait(self, until_ns: int, now_ns: int) -> None:
        """Wait until ``until_ns`` or, unless flying in real time, a datagram (or signal)."""
        timeout = max(0.0, (until_ns - now_ns) / NS_PER_S)
        if (self.started or self._held_clock_runs()) and not self.lockstep:
            if timeout > 0.0:
                self.sleep(timeout)
            return
        fds = [self.link.fileno()]
        if self._wake.fd is not None:
            fds.append(self._wake.fd)
        # flat-out lockstep: poll for the controls a little before blocking
        spin = self.sitl.lockstep_spin_s if (self.lockstep and self.started
                                             and self.speedup is None) else 0.0
        try:
            ready = poll_readable(fds, min(spin, timeout), timeout)
        except (OSError, ValueError):
            return
        self._wake.drain(ready)

    def run_once(self) -> None:
        """One pass of the loop: read, fly what is due, service timers, wait."""
        now = self.clock()
        self.handle_datagrams(now)
        if self.stopped:
            return
        if not self.lockstep:
            self.step_realtime(now)
            if self.stopped:
                return
        now = self.clock()
        self.service_timers(now)
        wake = now + self.resend_ns
        if self.controller is not None:
            wake = min(wake, self.next_heartbeat_ns)
            if self.last_send_ns is not None and (self.lockstep or not self.started):
                wake = min(wake, self.last_send_ns + self.resend_ns)
        if (self.started or self._held_clock_runs()) and not self.lockstep:
            wake = min(wake, self.next_deadline_ns())
        self._wait(wake, now)

    def startup_line(self) -> str:
        host, port = self.address[:2]
        mode = "lockstep" if self.lockstep else "real time"
        name = self.scenario.name if self.scenario is not None else "none"
        line = (f"octo-sim: listening on {host}:{port} ({mode}), plant {self.rate_hz:g} Hz, "
                f"profile {self.params.profile.name}, scenario {name}, seed {self.seed}")
        if self.lockstep:
            line += ", speedup " + ("max" if self.speedup is None else f"{self.speedup:g}")
        return line

    def run(self, install_signals: bool = True) -> int:
        """Run until stopped (signal, ``--duration``, a diverged plant); returns the exit code."""
        if install_signals:
            self._wake.install({signal.SIGTERM: lambda: self.stop(0),
                                signal.SIGINT: lambda: self.stop(0)})
        self._wall0_ns = self.clock()
        self.say(self.startup_line())
        try:
            while not self.stopped:
                self.run_once()
        finally:
            self._wake.restore()
            self.finish()
        return self.exit_code

    # --------------------------------------------------------------- stats
    def stats(self) -> dict:
        c = self.counters
        c.sim_time_s = self.sim_time_s
        out = {"mode": "lockstep" if self.lockstep else "real time"}
        out |= {k: v for k, v in asdict(c).items()}
        out["wall_s"] = round((self.clock() - self._wall0_ns) / NS_PER_S, 3)
        out["controller"] = (f"{self.controller[0]}:{self.controller[1]}"
                             if self.controller is not None else None)
        out["link"] = self.link.counters.as_dict()
        if self.link.required_check is not None:
            out["link"]["signing"] = self.link.required_check.counters.as_dict()
        return out

    def summary_line(self, stats: dict) -> str:
        link = stats["link"]
        return (f"octo-sim: stopped at t={stats['sim_time_s']:.3f} s: "
                f"{stats['physics_steps']} steps, {stats['states_sent']} states sent "
                f"({stats['resends']} resends), stale {stats['stale']}, "
                f"foreign {stats['foreign']}, invalid {stats['invalid']}, "
                f"garbage {link['garbage']}, overruns {stats['overruns']}, "
                f"motor timeouts {stats['motor_timeouts']}, wall {stats['wall_s']:.1f} s")

    def finish(self) -> None:
        stats = self.stats()
        if self.stats_json:
            try:
                Path(self.stats_json).write_text(json.dumps(stats, indent=2) + "\n",
                                                 encoding="utf-8")
            except OSError as exc:
                print(f"error: --stats-json: {exc}", file=sys.stderr, flush=True)
                self.exit_code = max(self.exit_code, 1)
        self.say(self.summary_line(stats))
        self.link.close()
