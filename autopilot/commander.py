"""The commander: arming, modes, failsafes, the landed state and the vehicle's health.

- **Arming** runs the pre-arm checks (:meth:`Commander.arming_refusal`: the simulator's
  state arrives and reports rotor speeds, and the estimator has converged:
  ``estimator not converged: ...``), puts pending parameter changes into effect
  (the controller is designed again), engages the controller bumplessly where the
  vehicle is, and opens the flight's telemetry log.  With a scenario the vehicle arms
  by itself and flies the scenario's schedule; without one the armed vehicle holds
  where it is (on the ground with the motors stopped, until a takeoff).  Disarming in
  the air needs param2 = 21196.
- **Modes** are PX4's (:mod:`octo_common.modes`); the :class:`autopilot.navigator.Navigator`
  it owns flies them and says where the position demand is.
- **Failsafes**: the simulator link's loss or a restarted simulator disarm; without a
  scenario, the GCS link's loss (no GCS HEARTBEAT for ``COM_DL_LOSS_T`` after one was
  heard) takes ``NAV_DLL_ACT`` and a battery level takes ``COM_LOW_BAT_ACT``; the
  navigator handles the offboard loss; without a scenario, the loss of the horizontal
  position in the air (the estimator no longer fuses the GPS: lost, or rejected by its
  gate) takes PX4's Descend: the altitude is held and lowered to the ground with no
  position hold, a CRITICAL STATUSTEXT says so, and a takeoff is refused without it.
- **Health**: the HEARTBEAT's mode and state (``MAV_STATE_CRITICAL`` on an aborted
  flight, or armed with the link lost, the battery critical or the GCS lost).

Vehicle time is the simulation time since arming (the ``time_usec`` of the states, on
which the plant and its disturbances run): a scenario's schedule follows it, so that a
period the loop missed does not shift the schedule against the plant.  The navigator's
clock is the simulation time in lockstep, else the monotonic clock since start.

The vehicle's state (where it is, how it moves) is the estimator's
(:class:`autopilot.estimator.Estimator`: the truth, or the EKF's estimate); the time and
the link are the simulator link's.

Owns: armed/finished/aborted, the arming time and hold point, the navigator, the GCS
link's heartbeat watch, the position-loss failsafe.
Must not: send frames (it reports through :class:`autopilot.notices.Notices`), run the
control law, or touch parameters other than by reading them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.battery import BatteryEvent
from autopilot.navigator import ON_GROUND, Navigator, OffboardSetpoint, nav_params_from
from autopilot.notices import Notices
from octo_common import hil, modes
from octo_common.scenario import Reference, Scenario

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming (MAVLink)
FORCE_ARM_DISARM = 21196
ZERO_COMMAND = (0.0,) * 8
_GCS_LOSS_ACTIONS = {1: "hold", 2: "return", 3: "land"}


@dataclass(frozen=True)
class Heartbeat:
    """The HEARTBEAT's vehicle fields."""

    base_mode: int
    custom_mode: int
    system_status: int


@dataclass(frozen=True)
class Setpoint:
    """What to fly this period: ``fly`` False (disarmed or finished), or the reference
    (None: armed on the ground with the motors stopped)."""

    fly: bool
    reference: Reference | None = None


NOT_FLYING = Setpoint(False)


class Commander:
    def __init__(self, notices: Notices, parameters, home: hil.Home, sim_link, control,
                 flight_logs, scenario: Scenario | None, duration_s: float | None,
                 lockstep: bool, hover_speed: float, clock: Callable[[], float] = time.monotonic,
                 estimator=None):
        self.notices = notices
        self.parameters = parameters
        self.home = home
        self.sim_link = sim_link
        # the state flown on: the estimator's (the simulator link's own sample without one)
        self.estimator = estimator
        self.vehicle = estimator if estimator is not None else sim_link
        self.position_lost = False
        self.control = control
        self.flight_logs = flight_logs
        self.scenario = scenario
        self.reference_schedule = scenario.reference if scenario else None
        self.duration_s = duration_s if duration_s is not None else (
            scenario.duration_s if scenario else None)
        self.lockstep = lockstep
        self._hover = hover_speed
        self._clock = clock
        self._boot = clock()
        self.nav = Navigator(nav_params_from(parameters), home)
        self.mission_progress: Callable[[str, int | None], None] = lambda kind, value: None
        self.armed = False
        self.finished = False
        #: The vehicle time (s since arming) of the period that finished the flight.
        self.finished_at_s: float | None = None
        self.aborted: str | None = None
        self.arm_usec = 0
        self.hold = Reference(0.0, 0.0, 0.0, 0.0)
        self._gcs_heartbeat: float | None = None
        self.gcs_lost = False
        self._last_refusal = -math.inf

    # -------------------------------------------------------------- clocks
    def vehicle_time(self) -> float:
        """Simulation time since arming (s)."""
        return (self.sim_link.sample.time_usec - self.arm_usec) * 1e-6

    def nav_time(self) -> float:
        if self.lockstep:
            s = self.sim_link.sample
            return s.time_usec * 1e-6 if s is not None else 0.0
        return self._clock() - self._boot

    def _state(self):
        s = self.vehicle.sample
        return s.state if s is not None else None

    # ---------------------------------------------------------------- arming
    def arming_refusal(self) -> str | None:
        """Why the vehicle may not arm now (None: it may)."""
        link = self.sim_link
        if not link.has_state:
            host, port = link.address
            return f"no state from the simulator at {host}:{port}"
        if link.sample.omega is None:
            return "the simulator reports no rotor speeds"
        if self.estimator is not None:
            return self.estimator.prearm_refusal()
        return None

    def _refuse_arming(self, reason: str) -> bool:
        now = self._clock()
        if now - self._last_refusal >= 1.0:
            self._last_refusal = now
            self.notices.say(f"arming refused: {reason}", mavlink.MAV_SEVERITY_WARNING)
        return False

    def wants_to_arm(self) -> bool:
        """A scenario arms by itself once (not after it finished or was aborted)."""
        return not self.armed and self.scenario is not None and not self.finished \
            and not self.aborted

    def try_arm(self) -> bool:
        reason = self.arming_refusal()
        if reason is None:
            reason = self.control.apply_pending_parameters()
        if reason is not None:
            return self._refuse_arming(reason)
        s = self.vehicle.sample
        self.control.engage(s)
        self.flight_logs.open_tlog()
        self.armed = True
        self.position_lost = False
        self.arm_usec = s.time_usec
        self.hold = Reference(s.state[0], s.state[1], s.state[2], s.state[5])
        if self.scenario is not None:
            self.control.set_flying(True)
            self.notices.say(f"armed, flying {self.scenario.name}")
            return True
        # all rotors (nearly) stopped: resting on the ground, not flying
        on_ground = max(s.omega) < 0.1 * self._hover
        self.control.set_flying(False)
        self.nav.arm(self.nav_time(), s.state, rotors_stopped=on_ground)
        self.notices.say(f"armed, {'on the ground' if on_ground else 'holding'} in "
                         f"{self.nav.mode.name}")
        return True

    def disarm(self, why: str) -> None:
        self.armed = False
        self.control.set_flying(False)
        self.nav.disarm()
        self.sim_link.send_controls(ZERO_COMMAND, False)
        self.notices.say(f"disarmed{': ' + why if why else ''}")
        self.flight_logs.close_tlog()

    def finish(self, why: str = "") -> None:
        self.finished_at_s = self.vehicle_time() if self.sim_link.sample is not None else None
        self.armed = False
        self.finished = True
        self.sim_link.send_controls(ZERO_COMMAND, False)
        self.notices.say(f"scenario {'ended: ' + why if why else 'complete'}, disarmed")

    def arm_disarm_command(self, param1: float, param2: float) -> int:
        """``MAV_CMD_COMPONENT_ARM_DISARM``: param1 1 arm, 0 disarm; param2 21196 forces.
        Arming runs the pre-arm checks (a refusal says why, in a STATUSTEXT); without a
        scenario the armed vehicle holds where it is.  Disarming in the air needs the
        force value."""
        forced = math.isfinite(param2) and int(param2) == FORCE_ARM_DISARM
        if param1 == 1.0:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if self.scenario is not None:
                self.notices.say("arming refused: a scenario arms by itself",
                                 mavlink.MAV_SEVERITY_WARNING)
                return mavlink.MAV_RESULT_DENIED
            self._last_refusal = -math.inf          # a command always gets its reason
            return mavlink.MAV_RESULT_ACCEPTED if self.try_arm() else mavlink.MAV_RESULT_DENIED
        if param1 == 0.0:
            if not self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if not (forced or self.landed()):
                self.notices.say("disarm refused: in flight (force with param2 21196)",
                                 mavlink.MAV_SEVERITY_WARNING,
                                 status="disarm refused: in flight")
                return mavlink.MAV_RESULT_DENIED
            self.disarm("forced" if forced else "")
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED

    # -------------------------------------------------------------- flying
    def setpoint(self) -> Setpoint:
        """What to fly this period (the scenario's schedule, or the navigator's demand);
        ends a scenario at its duration."""
        s = self.vehicle.sample
        if self.duration_s is not None and self.vehicle_time() >= self.duration_s - 1e-9:
            self.finish()
            return NOT_FLYING
        if self.scenario is not None:
            return Setpoint(True, self.reference_schedule.at(self.vehicle_time()))
        if self.estimator is not None and not self.position_lost:
            self.check_position()
        ref, events = self.nav.step(self.nav_time(), s.state)
        if events:
            self.nav_events(events)
        if not self.armed:
            return NOT_FLYING
        return Setpoint(True, ref)

    def nav_events(self, events) -> None:
        for e in events:
            if e.kind == "mode":
                self.notices.line(f"mode {e.value.name}{' (' + e.text + ')' if e.text else ''}")
            elif e.kind == "say":
                self.notices.say(e.text, e.value)
            elif e.kind in ("current", "reached", "mission_complete"):
                if e.kind == "reached":
                    self.notices.line(f"mission item {e.value} reached")
                elif e.kind == "mission_complete":
                    self.notices.say("mission complete")
                self.mission_progress(e.kind, e.value)
            elif e.kind == "landed":
                self.notices.say("landed")
            elif e.kind == "in_air":
                self.notices.say("in the air")
            elif e.kind == "disarm":
                self.disarm(e.text)

    def take_request_events(self) -> None:
        """Act on what the requests since the last step caused (a request made while
        disarmed is not followed by a step)."""
        events = self.nav.take_events()
        if events:
            self.nav_events(events)

    # ------------------------------------------------------------ requests
    #: The modes that hold or fly to a horizontal position (refused without one).
    POSITION_MODES = (modes.POSCTL, modes.LOITER, modes.TAKEOFF, modes.MISSION, modes.RTL,
                      modes.OFFBOARD)

    def _no_position(self) -> str | None:
        if self.estimator is not None and not self.estimator.horizontal_position_ok():
            return "no position estimate (GPS)"
        return None

    def set_mode(self, mode: modes.FlightMode) -> str | None:
        """Enter ``mode`` (DO_SET_MODE, SET_MODE); None when done, else why not."""
        if mode in self.POSITION_MODES and self.armed and self._no_position():
            return self._no_position()
        return self.nav.set_mode(mode, self.nav_time(), self._state())

    def change_speed(self, speed: float) -> str | None:
        if speed == -1 or (math.isfinite(speed) and 0.0 < speed <= 20.0):
            self.nav.cruise_override = speed if speed > 0 else None
            return None
        return f"speed {speed:g} m/s (0 < speed <= 20, or -1)"

    def start_mission(self, first: int) -> str | None:
        if self.armed and self._no_position():
            return self._no_position()
        return self.nav.start_mission(self.nav_time(), self._state(), first)

    def return_to_launch(self) -> str | None:
        if self.armed and self._no_position():
            return self._no_position()
        return self.nav.set_mode(modes.RTL, self.nav_time(), self._state()) \
            if self.armed else "not armed"

    def takeoff(self, down: float | None, alt_amsl: float | None = None) -> str | None:
        """NAV_TAKEOFF to ``down`` (NED z; None: MIS_TAKEOFF_ALT above home), asked for as
        ``alt_amsl`` (m)."""
        if self._no_position():
            return self._no_position()
        home = self.nav.home
        if down is not None and home is not None and down > home[2]:
            return (f"altitude {alt_amsl:g} m is below home "
                    f"({self.home.alt_m - home[2]:g} m AMSL; param7 is AMSL)")
        return self.nav.takeoff(self.nav_time(), self._state(), down)

    def land(self, north: float | None, east: float | None) -> str | None:
        return self.nav.land(self.nav_time(), self._state(), (north, east))

    def reposition(self, target: tuple, speed: float | None) -> str | None:
        if self.armed and self._no_position():
            return self._no_position()
        return self.nav.reposition(self.nav_time(), self._state(), target, speed)

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        self.nav.set_offboard(sp)

    def offboard_context(self) -> tuple[float, float, tuple]:
        """(nav time, yaw, position) an offboard setpoint is read against."""
        s = self.vehicle.sample
        yaw, pos = (s.state[5], s.state[:3]) if s is not None else (0.0, (0.0, 0.0, 0.0))
        return self.nav_time(), yaw, pos

    def mission_uploaded(self, items: tuple) -> None:
        self.nav.set_mission(items, self.nav_time(), self._state())

    def set_mission_current(self, seq: int) -> None:
        self.nav.set_mission_current(seq, self.nav_time(), self._state())

    def mission_status(self) -> tuple[int, bool]:
        """(MISSION_STATE of the mission, whether the vehicle is in MISSION mode)."""
        return self.nav.mission_state, self.nav.mode == modes.MISSION

    # ----------------------------------------------------------- failsafes
    def gcs_heartbeat(self) -> None:
        """A GCS HEARTBEAT came (signed, when signing is on)."""
        self._gcs_heartbeat = self._clock()
        if self.gcs_lost:
            self.gcs_lost = False
            self.notices.say("GCS link regained")

    def _flying_free(self) -> bool:
        """Armed, in the air, and not flying a scenario: a failsafe may act."""
        return self.armed and self.scenario is None and self.nav.landed_state != ON_GROUND

    def check_gcs_link(self) -> None:
        """The GCS link-loss failsafe (PX4's COM_DL_LOSS_T / NAV_DLL_ACT): armed and in
        the air, no GCS HEARTBEAT for COM_DL_LOSS_T seconds after one was heard."""
        last = self._gcs_heartbeat
        if last is None or self.gcs_lost:
            return
        timeout = self.parameters.get("COM_DL_LOSS_T")
        if self._clock() - last <= timeout:
            return
        self.gcs_lost = True
        action = _GCS_LOSS_ACTIONS.get(self.parameters.get("NAV_DLL_ACT"))
        if action and self._flying_free():
            self.notices.say(f"GCS link lost for {timeout} s: {action}",
                             mavlink.MAV_SEVERITY_CRITICAL)
            self.nav.failsafe(action, self.nav_time(), self._state(), "GCS link lost")
        else:
            self.notices.say("GCS link lost", mavlink.MAV_SEVERITY_WARNING)

    def battery_event(self, event: BatteryEvent) -> None:
        """A battery warning level got worse (PX4's COM_LOW_BAT_ACT)."""
        self.notices.say(event.text, event.severity)
        action = self.parameters.get("COM_LOW_BAT_ACT")
        critical = event.level >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        emergency = event.level >= mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        if not self._flying_free():
            return
        if (action == 2 and critical) or (action == 3 and emergency):
            self.nav.failsafe("land", self.nav_time(), self._state(), "battery")
        elif action == 3 and critical:
            self.nav.failsafe("return", self.nav_time(), self._state(), "battery")

    def check_position(self) -> None:
        """The position-loss failsafe (PX4's Descend): armed in the air without a
        scenario, a horizontal position the estimator no longer vouches for is given
        up: hold the altitude and descend to land, and say so."""
        if not self._flying_free() or self.estimator.horizontal_position_ok():
            return
        self.position_lost = True
        status = self.estimator.status()
        why = "GPS rejected" if status is not None and status.gps_aiding else "GPS lost"
        self.notices.say(f"{why}: position hold lost, holding altitude and descending to land",
                         mavlink.MAV_SEVERITY_CRITICAL, status=f"{why}: descending to land")
        self.nav.failsafe("descend", self.nav_time(), self._state(), why)

    def simulator_link_lost(self, silent_s: float) -> None:
        timeout = self.sim_link.link_timeout_s
        if self.armed:
            self.aborted = f"simulator link lost for {silent_s:.2f} s"
            self.notices.say(f"simulator link lost: no state for {timeout:.2f} s; disarmed",
                             mavlink.MAV_SEVERITY_CRITICAL)
            self.disarm("")
        else:
            self.notices.say(f"simulator link lost: no state for {timeout:.2f} s",
                             mavlink.MAV_SEVERITY_WARNING)

    def simulator_restarted(self) -> None:
        """A flying vehicle is disarmed at once (its state has jumped); the caller then
        sets the vehicle back to its start (a scenario that was aborted stays aborted)."""
        if self.armed:
            self.aborted = self.aborted or "the simulator restarted under a flying vehicle"
            self.notices.say("simulator restarted during the flight",
                             mavlink.MAV_SEVERITY_CRITICAL)
            self.disarm("the simulator restarted")

    def reset(self, keep_aborted: bool = False) -> None:
        """Forget the flight (home, mode) as after a reboot; parameters and the mission
        stay."""
        mission = self.nav.mission
        self.nav = Navigator(nav_params_from(self.parameters), self.home)
        self.nav.set_mission(mission, 0.0, None)
        if not (keep_aborted and self.scenario is not None):
            self.aborted = None

    def parameters_changed(self) -> None:
        self.nav.update_params(nav_params_from(self.parameters))

    # -------------------------------------------------------------- status
    def landed(self) -> bool:
        """On the ground: the navigator's landed state; flying a scenario, within 0.2 m of
        the arming altitude and slower than 0.3 m/s."""
        s = self.vehicle.sample
        if s is None or not self.armed:
            return True
        if self.scenario is None:
            return self.nav.landed_state == ON_GROUND
        x = s.state
        return abs(x[2] - self.hold.z) < 0.2 and math.hypot(x[6], x[7], x[8]) < 0.3

    def landed_state(self) -> int:
        if self.scenario is not None:
            return mavlink.MAV_LANDED_STATE_IN_AIR if self.armed else \
                mavlink.MAV_LANDED_STATE_ON_GROUND
        return self.nav.landed_state

    def home_ned(self) -> tuple | None:
        return self.nav.home

    def heartbeat(self, battery_level: int) -> Heartbeat:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.scenario is not None:
            custom = (modes.MISSION if self.armed else modes.POSCTL).custom_mode
        else:
            custom = self.nav.mode.custom_mode
        battery_critical = battery_level >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        if self.aborted or (self.armed and (not self.sim_link.link_ok or battery_critical
                                            or self.gcs_lost)):
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return Heartbeat(base, custom, status)
