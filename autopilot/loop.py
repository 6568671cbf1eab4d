"""The loop: the fixed-rate and lockstep schedulers, the order of the modules in each
period, and the loop's timing statistics.

Real time (default): one period every ``1 / controller.rate_hz`` on absolute deadlines
of the monotonic clock (sleep, then spin the last ``realtime.spin_s``).  In each period,
in this order:

1. the simulator link is drained (:meth:`SimulatorLink.poll`: the newest state, a
   restarted simulator, the simulator's answers to forwarded commands);
1b. after a new state, the estimator takes the sensor samples of the new state
   datagrams (:meth:`Estimator.update`): from here on the state flown on, reported and
   checked is the estimator's (the truth itself with ``estimator: truth``);
2. the commander checks the links (the simulator link's timeout, the GCS link's
   heartbeat);
3. a new state drains the battery (its warning levels go to the commander);
4. a scenario arms by itself once the pre-arm checks pass;
5. armed, the commander gives the setpoint and flight control runs the core on the
   state; the rotor commands go to the simulator at once; the FDI's estimates are
   watched; disarmed, zero commands go out (they also tell the simulator where we are);
6. the MAVLink server serves the GCS input within its budget, the parameter lists and
   mission transfers in progress, and the simulator's late answers;
7. the streams that are due go out; the logs hand their rows to the writer thread; the
   live status line is shown when it is due.

It measures itself: the period error (wake time minus deadline), the compute time of a
period (wall and the process's CPU time), the time of each step (``phases_us``), the time
from a state's arrival at the socket (the kernel's time stamp) to the commands for it
going out, and missed periods, told apart by cause: a period missed after a cycle
whose CPU time used up the period is the loop's own work (``missed_by_overrun``); one
missed while the process did no work (the host stopped it: a gap in wall time without
CPU time) is a host stall (``missed_by_host_stall``, with how late each such wake was).

Lockstep: the loop runs on the simulator's clock.  Each new state (its ``time_usec``) is
answered with the controls for it, computed with the period as step (steps 3-5); a state
seen again (a resend) is answered with the same controls, unless the vehicle was armed or
disarmed since (by a ground station): those are computed afresh, or the simulator, which
holds time at 0 until armed controls come, would wait for ever.  While the simulator answers
within ``lockstep_spin_s`` (flying flat out), the loop polls for the next state instead
of blocking.

Owns: the schedulers, the period histograms, the loop's statistics.
Must not: decide anything itself: each step is a call to the module that owns it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from octo_common.flight_log import AUTHORITY_CODES, MODE_CODES
from octo_common.timing import DeadlineScheduler, Histogram, poll_readable

ZERO_COMMAND = (0.0,) * 8
#: The steps of a period timed on their own (``phases_us`` in the statistics).
PHASES = ("simulator_in", "control", "gcs_in", "telemetry", "logs")
#: A host stall may last this long and still be told apart (us).
STALL_LIMIT_US = 1_000_000


@dataclass(frozen=True)
class LoopModules:
    """The modules the loop calls, in the order it calls them."""

    sim_link: object
    commander: object
    battery: object
    control: object
    failures: object
    server: object
    streams: object
    links: object
    notices: object
    status: object
    estimator: object = None        # autopilot.estimator.Estimator (None: fly the truth)


class ControlLoop:
    def __init__(self, modules: LoopModules, period_s: float, spin_s: float, lockstep: bool,
                 lockstep_spin_s: float, lockstep_resend_s: float):
        self.m = modules
        self.period_s = period_s
        self.lockstep = lockstep
        self.lockstep_spin_s = lockstep_spin_s
        self.lockstep_resend_s = lockstep_resend_s
        self._last_out = None             # the core's output of the last period flown
        self.scheduler = DeadlineScheduler(period_s, spin_s)
        self.period_error = Histogram()
        self.compute = Histogram()
        self.compute_cpu = Histogram()
        self.phases = {name: Histogram() for name in PHASES}
        self.state_to_command = Histogram()
        self.missed_by_overrun = 0
        self.missed_by_host_stall = 0
        self.host_stalls = Histogram(STALL_LIMIT_US)
        self.cpu_clock = time.process_time_ns      # the process's CPU time (tests replace it)
        self.running = True

    # ------------------------------------------------------------- steps
    def _links(self) -> bool:
        """Steps 1-3: drain the simulator link, check the links; True on a new state."""
        m = self.m
        got = m.sim_link.poll()
        if got.fresh and m.estimator is not None:          # step 1b
            m.estimator.update(m.sim_link.take_samples())
        if got.link_up:
            m.notices.say("simulator link up")
        silent = m.sim_link.check_timeout()
        if silent is not None:
            m.commander.simulator_link_lost(silent)
        m.commander.check_gcs_link()
        if got.fresh:
            s = m.sim_link.sample
            event = m.battery.update(s.time_usec, s.omega)
            if event is not None:
                m.commander.battery_event(event)
        return got.fresh

    def _control(self, fresh: bool) -> None:
        """Step 5: one control period, the commands sent first."""
        m = self.m
        sp = m.commander.setpoint()
        if not sp.fly:
            return
        if sp.reference is None:                 # on the ground: motors stopped
            m.control.idle()
            m.sim_link.send_controls(ZERO_COMMAND, True)
            return
        s = m.sim_link.sample
        flown = m.estimator.sample if m.estimator is not None else s
        t = m.commander.vehicle_time()
        if m.control.loss_monitor.lost:           # a scenario's vehicle was lost
            self._terminated(s, t, sp.reference)
            return
        out = m.control.step(flown, fresh, sp.reference)
        self._last_out = out
        m.sim_link.send_controls(out.omega_cmd, True)
        arrival = m.sim_link.state_arrival_ns
        if fresh and arrival is not None and not self.lockstep:
            self.state_to_command.add((time.time_ns() - arrival) * 1e-3)
        m.failures.watch(out.w_est, s.time_usec)
        m.failures.record_allocation(AUTHORITY_CODES[out.authority], out.saturated,
                                     MODE_CODES[out.mode], out.spin_rate)
        m.control.report_mode(t, out)
        m.control.log_period(t, s, sp.reference, out, flown)
        if m.commander.scenario is not None:
            loss = m.control.judge_loss(t, s, sp.reference.z)
            if loss is not None:
                m.notices.say(f"vehicle lost: {loss.reason}; flight terminated, motors off",
                              mavlink.MAV_SEVERITY_CRITICAL,
                              status=f"vehicle lost ({loss.kind}): motors off")

    def _terminated(self, s, t: float, ref) -> None:
        """A period after a scenario's vehicle was lost, as the in-process runner flies it
        (:mod:`sim_bridge.offline`): without a ground the flight ends at once; with one
        the motors stay off and the flight ends when the vehicle is on the ground."""
        m = self.m
        if not m.control.params.plant.ground or s.state[2] >= 0.0:
            m.commander.finish("vehicle lost")
            return
        out = m.control.terminated_output(s, self._last_out)
        m.sim_link.send_controls(out.omega_cmd, True)
        m.failures.record_allocation(AUTHORITY_CODES[out.authority], out.saturated,
                                     MODE_CODES[out.mode], out.spin_rate)
        m.control.log_period(t, s, ref, out, m.estimator.sample if m.estimator is not None
                             else s)

    def _gcs_in(self) -> None:
        """Step 6."""
        m = self.m
        m.server.serve(None if self.lockstep else self.scheduler.next_ns)
        for result in m.sim_link.expired():
            m.server.forwarded_results([result])

    def _telemetry(self) -> None:
        msgs = self.m.streams.due_messages()
        if msgs:
            self.m.links.send_all(*msgs)

    def _logs(self) -> None:
        m = self.m
        m.control.tick_log()
        m.links.tick_log()
        m.status.tick()

    def _after_control(self) -> None:
        """Steps 6-7, each timed."""
        clock = time.perf_counter_ns
        phases = self.phases
        t0 = clock()
        self._gcs_in()
        t1 = clock()
        self._telemetry()
        t2 = clock()
        self._logs()
        t3 = clock()
        phases["gcs_in"].add((t1 - t0) * 1e-3)
        phases["telemetry"].add((t2 - t1) * 1e-3)
        phases["logs"].add((t3 - t2) * 1e-3)

    def cycle(self) -> None:
        """One real-time period (after the wake), each step timed."""
        m = self.m
        clock = time.perf_counter_ns
        phases = self.phases
        t0 = clock()
        fresh = self._links()
        t1 = clock()
        if m.commander.wants_to_arm() and m.commander.try_arm():
            fresh = True
        if m.commander.armed and m.sim_link.sample is not None:
            self._control(fresh)
        else:
            m.sim_link.send_controls(ZERO_COMMAND, False)
        t2 = clock()
        phases["simulator_in"].add((t1 - t0) * 1e-3)
        phases["control"].add((t2 - t1) * 1e-3)
        self._after_control()

    def lockstep_cycle(self) -> None:
        """Serve one state (or a resend) from the simulator (the phases timed as in real
        time, the simulator's input and the control only for a state)."""
        m = self.m
        t0 = time.monotonic_ns()
        s_before = m.sim_link.sample.time_usec if m.sim_link.sample is not None else None
        fresh = self._links()
        t1 = time.monotonic_ns()
        if fresh:
            if m.sim_link.is_resend(s_before) \
                    and m.sim_link.answered_armed == m.commander.armed:
                m.sim_link.answer_resend()
            elif m.commander.wants_to_arm():
                if m.commander.try_arm():
                    self._control(True)
                else:                    # not yet (the estimator converging): wait here
                    m.sim_link.send_controls(ZERO_COMMAND, False)
            elif m.commander.armed:
                self._control(True)
            else:
                m.sim_link.send_controls(ZERO_COMMAND, False)
            t2 = time.monotonic_ns()
            self.compute.add((t2 - t0) * 1e-3)
            self.phases["simulator_in"].add((t1 - t0) * 1e-3)
            self.phases["control"].add((t2 - t1) * 1e-3)
        self._after_control()

    # -------------------------------------------------------------- runners
    def finished(self) -> bool:
        return not self.running or self.m.commander.finished

    def run_realtime(self) -> None:
        sched = self.scheduler
        sched.start(0.01)
        clock = sched.clock
        cpu = self.cpu_clock
        period_ns = sched.period_ns
        last_cpu_ns = 0
        while not self.finished():
            missed = sched.missed
            deadline, wake = sched.wait()
            skipped = sched.missed - missed
            if skipped:
                self._classify_missed(skipped, last_cpu_ns >= period_ns,
                                      (wake - deadline + skipped * period_ns) * 1e-3)
            self.period_error.add((wake - deadline) * 1e-3)
            c0 = cpu()
            self.cycle()
            last_cpu_ns = cpu() - c0
            self.compute.add((clock() - wake) * 1e-3)
            self.compute_cpu.add(last_cpu_ns * 1e-3)

    def _classify_missed(self, skipped: int, own_work: bool, late_us: float) -> None:
        """Periods were missed: after a cycle whose CPU time used up a period, by the
        loop's own work; else the host stopped the process (``late_us``: how late the
        wake came)."""
        if own_work:
            self.missed_by_overrun += skipped
        else:
            self.missed_by_host_stall += skipped
            self.host_stalls.add(late_us)

    def run_lockstep(self) -> None:
        m = self.m
        fds = [m.sim_link.fileno()] + m.links.fileno_list()
        hello_due = 0.0
        spin_s = self.lockstep_spin_s
        quick = False
        while not self.finished():
            if m.sim_link.sample is None and time.monotonic() >= hello_due:
                # until the first state: disarmed controls tell the simulator where we are
                m.sim_link.send_controls(ZERO_COMMAND, False)
                hello_due = time.monotonic() + self.lockstep_resend_s
            t0 = time.monotonic()
            poll_readable(fds, spin_s if quick else 0.0, 0.05)
            quick = time.monotonic() - t0 < spin_s
            self.lockstep_cycle()

    def run(self) -> None:
        if self.lockstep:
            self.run_lockstep()
        else:
            self.run_realtime()

    # ---------------------------------------------------------------- stats
    def statistics(self) -> dict:
        """NAMED_VALUE_FLOAT values of the loop (the STATS stream)."""
        return {
            "PERR_P99": self.period_error.percentile(99) or 0.0,
            "PERR_MAX": self.period_error.max,
            "COMP_P99": self.compute.percentile(99) or 0.0,
            "MISSED": float(self.scheduler.missed),
            "SIM_STALE": float(self.m.sim_link.counters.dropped_stale),
            "SIM_LOST": float(self.m.sim_link.frames_lost),
        }

    def load(self) -> float:
        """Busy fraction of the loop (SYS_STATUS.load)."""
        c = self.compute
        return min(1.0, c.total / max(1, c.count) * 1e-6 / self.period_s)

    def stats(self) -> dict:
        return {
            "cycles": self.scheduler.cycles if not self.lockstep else self.compute.count,
            "period_error_us": self.period_error.summary() if not self.lockstep else None,
            "spin_us": self.scheduler.spin_ns * 1e-3 if not self.lockstep else None,
            "compute_us": self.compute.summary(),
            "missed_periods": self.scheduler.missed if not self.lockstep else None,
            "missed_by_overrun": self.missed_by_overrun if not self.lockstep else None,
            "missed_by_host_stall": self.missed_by_host_stall if not self.lockstep else None,
            "host_stalls_late_us": self.host_stalls.summary() if not self.lockstep else None,
            "compute_cpu_us": self.compute_cpu.summary() if not self.lockstep else None,
            "phases_us": {name: h.summary() for name, h in self.phases.items()},
            "state_to_command_us": self.state_to_command.summary()
            if not self.lockstep else None,
        }
