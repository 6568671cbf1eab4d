"""GPS fusion: the receiver's fix judged, its position and velocity fused against the
estimate of the time they were measured, a glitch told from a jump that stays.

The GPS delivers data ``gps_delay_s`` old.  PX4 runs its filter on a delayed time
horizon with an output predictor to bring it to the present; that doubles the state
work.  Here one filter runs at the present and this module keeps a buffer of its past
positions and velocities (:meth:`GpsFusion.record`, after every prediction): the
innovation is the measurement minus the buffered estimate at the measurement's time
(with every correction made since then added to it), and the correction is applied to
the present state.  This neglects how the error moved over the 0.12 s delay (errors
here evolve over seconds), at the cost of one buffer look-up.

A fix is refused below 3D, with too few satellites, an unknown or too large accuracy,
or a latitude or longitude out of range.  The first usable fix gives the local origin
when none was given (as PX4), and starts GPS aiding: position and velocity are set to
the GPS's.  Velocity and position then have N-sigma gates (``gps_vel_gate``,
``gps_pos_gate``); a position rejected for ``gps_reset_timeout_s`` in a row resets the
position to the GPS (a jump that stays).

Owns: the origin, the delay buffer, the GPS's fusions and their timers (last fused,
good since, rejected since, last glitch) and their latest innovations and test ratios.
Must not: decide when a fusion may run (:mod:`.ekf` schedules the two fusions a fix
brings), or touch the state but through :class:`.error_state.ErrorState`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from autopilot.estimation.error_state import POS, VEL, ErrorState
from autopilot.estimation.params import EkfParams
from octo_common.hil import Home, global_to_ned
from octo_common.sensor_samples import FIX_3D, UNKNOWN_ACCURACY, GpsSample

_EYE3 = np.eye(3)


@dataclass(frozen=True)
class GpsMeasurement:
    """A usable fix in the local frame: received at ``t``, measured at ``t_meas``."""
    t: int
    t_meas: int
    ned: tuple
    vel: tuple
    position_variance: tuple


class GpsFusion:
    def __init__(self, params: EkfParams, origin: Home | None):
        self.params = params
        self.origin = origin
        self.aiding = False
        self.last_fused_us: int | None = None      # GPS velocity or position
        self.position_fused_us: int | None = None  # GPS position (or a reset to it)
        self.good_since_us: int | None = None
        self._rejected_since_us: int | None = None
        self.glitch_us: int | None = None
        self._history: deque = deque(maxlen=512)
        self.innovations = {"vel": (0.0, 0.0, 0.0), "pos": (0.0, 0.0, 0.0)}
        self.test_ratios = {"vel": 0.0, "pos_horiz": 0.0, "pos_vert": 0.0}
        self.fused = {"gps_vel": 0, "gps_pos": 0}
        self.counts = {"gps_vel_rejected": 0, "gps_pos_rejected": 0, "gps_resets": 0}

    def usable(self, s: GpsSample) -> bool:
        """The fix is good enough to fuse (3D, satellites, accuracy, coordinates)."""
        p = self.params
        return not (s.fix_type < FIX_3D or s.satellites_visible < p.gps_min_satellites
                    or s.eph == UNKNOWN_ACCURACY or s.eph * 0.01 > p.gps_max_eph_m
                    or s.epv * 0.01 > p.gps_max_epv_m
                    or not -900_000_000 <= s.lat <= 900_000_000
                    or not -1_800_000_000 <= s.lon <= 1_800_000_000)

    def take_origin(self, s: GpsSample) -> bool:
        """The fix becomes the local origin when there is none; True when it did."""
        if self.origin is not None:
            return False
        self.origin = Home(s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3)
        return True

    def measurement(self, s: GpsSample) -> GpsMeasurement:
        """A usable fix (:meth:`usable`) in the local frame, with its variances; the
        first of a run of good fixes also starts the good-since timer."""
        p = self.params
        t = s.time_usec
        ned = global_to_ned(self.origin, s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3)
        vel = (s.vn * 0.01, s.ve * 0.01, s.vd * 0.01)
        if self.good_since_us is None:
            self.good_since_us = t
        sigma_p = p.gps_pos_noise_m
        sigma_pv = p.gps_pos_noise_m * p.gps_vertical_scale
        if p.use_gps_accuracy:
            sigma_p = max(sigma_p, s.eph * 0.01)
            sigma_pv = max(sigma_pv, s.epv * 0.01)
        var_p = (sigma_p * sigma_p, sigma_p * sigma_p, sigma_pv * sigma_pv)
        return GpsMeasurement(t, t - round(p.gps_delay_s * 1e6), tuple(ned), vel, var_p)

    # ------------------------------------------------------------- buffer

    def record(self, t_usec: int, state: ErrorState) -> None:
        """Buffer the estimate just predicted (less the corrections so far)."""
        p, v, cp, cv = state.pos, state.v, state.corr_p, state.corr_v
        self._history.append((t_usec, p[0] - cp[0], p[1] - cp[1], p[2] - cp[2],
                              v[0] - cv[0], v[1] - cv[1], v[2] - cv[2]))

    def _past_state(self, state: ErrorState, t_usec: int) -> tuple:
        """The buffered estimate nearest ``t_usec`` (position, velocity), with every
        correction made since then added."""
        entry = None
        for item in reversed(self._history):
            entry = item
            if item[0] <= t_usec:
                break
        if entry is None:
            return (*state.pos, *state.v)
        cp, cv = state.corr_p, state.corr_v
        return (entry[1] + cp[0], entry[2] + cp[1], entry[3] + cp[2],
                entry[4] + cv[0], entry[5] + cv[1], entry[6] + cv[2])

    # ------------------------------------------------------------ fusions

    def start_aiding(self, state: ErrorState, m: GpsMeasurement) -> None:
        self._reset(state, m)
        self.aiding = True

    def fuse_velocity(self, state: ErrorState, m: GpsMeasurement) -> None:
        p = self.params
        past = self._past_state(state, m.t_meas)
        innov = tuple(m.vel[i] - past[3 + i] for i in range(3))
        var = p.gps_vel_noise_m_s ** 2
        gate2 = p.gps_vel_gate ** 2
        ratio = max(innov[i] ** 2 / (gate2 * (state.variance(VEL + i) + var))
                    for i in range(3))
        self.innovations["vel"] = innov
        self.test_ratios["vel"] = ratio
        if ratio > 1.0:
            self.counts["gps_vel_rejected"] += 1
            return
        state.fuse_block(VEL, _EYE3, np.array(innov), np.full(3, var))
        state.inject()
        self.fused["gps_vel"] += 1
        self.last_fused_us = m.t

    def fuse_position(self, state: ErrorState, m: GpsMeasurement) -> None:
        p = self.params
        t, ned, var = m.t, m.ned, m.position_variance
        past = self._past_state(state, m.t_meas)
        innov = (ned[0] - past[0], ned[1] - past[1], ned[2] - past[2])
        gate2 = p.gps_pos_gate ** 2
        ratios = [innov[i] ** 2 / (gate2 * (state.variance(POS + i) + var[i]))
                  for i in range(3)]
        self.innovations["pos"] = innov
        self.test_ratios["pos_horiz"] = max(ratios[0], ratios[1])
        self.test_ratios["pos_vert"] = ratios[2]
        if max(ratios) <= 1.0:
            state.fuse_block(POS, _EYE3, np.array(innov), np.array(var))
            state.inject()
            self.fused["gps_pos"] += 1
            self.last_fused_us = t
            self.position_fused_us = t
            self._rejected_since_us = None
            return
        self.counts["gps_pos_rejected"] += 1
        self.glitch_us = t
        self.good_since_us = None
        if self._rejected_since_us is None:
            self._rejected_since_us = t
        elif (t - self._rejected_since_us) * 1e-6 >= p.gps_reset_timeout_s:
            self._reset(state, m)
            self.counts["gps_resets"] += 1

    def _reset(self, state: ErrorState, m: GpsMeasurement) -> None:
        """Position and velocity set to the GPS's (moved on by the delay at the present
        velocity), their variances to the GPS's."""
        delay = self.params.gps_delay_s
        ned = tuple(m.ned[i] + m.vel[i] * delay for i in range(3))
        state.reset_position_velocity(ned, m.vel, self.params.gps_pos_noise_m,
                                      self.params.gps_vel_noise_m_s)
        self.last_fused_us = m.t
        self.position_fused_us = m.t
        self._rejected_since_us = None

    # ------------------------------------------------------------- status

    def fresh(self, now_usec: int, since_us: int | None) -> bool:
        """``since_us`` (a fusion time of this module) within ``gps_timeout_s``."""
        return since_us is not None and (now_usec - since_us) * 1e-6 <= self.params.gps_timeout_s
