"""MAV_CMD_INJECT_FAILURE at the simulator: the fault a command asks for, applied to the
plant (rotors) or to the simulated sensors, with the result code and the line to print.

A rotor failure is physical: it goes to the plant at once, and the controller learns of
it only through the rotor speeds.  A sensor failure (units gyro 0, accel 1, mag 2,
baro 3, gps 4, :func:`octo_common.failures.sensor_failure_of`) goes to the samples
delivered from then on, and only a profile that simulates sensors takes one.

Owns: turning a command's parameters into an applied fault, its MAV_RESULT and its line.
Must not: send or print anything, or know the link, the clock or the controller (the
simulator acknowledges the command and says the lines).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from octo_common import failures


@dataclass(frozen=True)
class FailureOutcome:
    """What an injection came to: ``result`` (MAV_RESULT), the line to print (``said``),
    or the warning (``warned``), and how many plant faults it applied."""

    result: int
    said: str | None = None
    warned: str | None = None
    faults_applied: int = 0


def inject_failure(params: tuple, t_s: float, plant, sensors, profile_name: str
                   ) -> FailureOutcome:
    """Apply the failure of MAV_CMD_INJECT_FAILURE ``params`` (param1..param4) at
    simulation time ``t_s`` to ``plant`` or ``sensors`` (None: no simulated sensors)."""
    unit, kind, instance, value = params
    if failures.SENSOR_UNIT_NAMES.get(unit) is not None:
        return _inject_sensor_failure(unit, kind, instance, t_s, plant, sensors, profile_name)
    try:
        faults = failures.faults_of(unit, kind, instance, value, t_s)
    except ValueError as exc:
        return FailureOutcome(mavlink.MAV_RESULT_DENIED, warned=f"failure injection refused: {exc}")
    if faults is None:
        return FailureOutcome(mavlink.MAV_RESULT_UNSUPPORTED)
    for fault in faults:
        plant.apply_fault(fault)
    return FailureOutcome(mavlink.MAV_RESULT_ACCEPTED,
                          said=f"fault by command t={t_s:.3f} s: {failures.describe(faults)}",
                          faults_applied=len(faults))


def _inject_sensor_failure(unit, kind, instance, t_s: float, plant, sensors,
                           profile_name: str) -> FailureOutcome:
    """The line printed says where the vehicle was."""
    try:
        failure = failures.sensor_failure_of(unit, kind, instance)
    except ValueError as exc:
        return FailureOutcome(mavlink.MAV_RESULT_DENIED, warned=f"failure injection refused: {exc}")
    if sensors is None:
        return FailureOutcome(mavlink.MAV_RESULT_UNSUPPORTED, warned=(
            f"failure injection refused: {failure.describe()}: profile {profile_name} "
            "simulates no sensors"))
    try:
        sensors.inject(failure)
    except ValueError as exc:
        return FailureOutcome(mavlink.MAV_RESULT_DENIED, warned=f"failure injection refused: {exc}")
    x, y, z = plant.state[:3]
    return FailureOutcome(mavlink.MAV_RESULT_ACCEPTED, said=(
        f"sensor failure by command t={t_s:.3f} s: {failure.describe()} "
        f"(vehicle at N {x:.3f} E {y:.3f} D {z:.3f} m)"))
