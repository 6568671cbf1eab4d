"""The estimator against the truth, and what flying on it costs the paper's claim.

    python benchmarks/estimation_error.py [--jobs 2] [--duration S] [--iris-accel] [--exact-gps]

Flies the canonical manoeuvre (``paper/fault_free``) and the four paper fault scenarios
in ``realistic_ekf`` (the controller flies on the EKF's estimate from the simulated
sensors) and prints, per flight, the estimation error against the truth (attitude RMS
and max, velocity RMS, horizontal and vertical position RMS).  Then, per scenario, its
deviation from its fault-free twin (same seed: same gusts, same sensor noise) in
``realistic_ekf`` next to the same in ``realistic`` (flying on the truth), both measured
in this run, with their ratio; and the FDI false alarms of each twin.

``--iris-accel`` flies the canonical flight once more with the accelerometer bias of
PX4's Gazebo iris model (turn-on 0.196 m/s^2, random walk 0.006 m/s^3/sqrt(Hz)) instead
of the calibrated defaults of ``params/sensors.yaml``, to show what an unobservable
bias does to the attitude.

``--exact-gps`` is a what-if, not a flight the vehicle can fly: it flies the
``realistic_ekf`` flights once more with each GPS sample handed to the estimator as the
sensor model made it, instead of in HIL_GPS's integers (latitude and longitude in
1e-7 deg, about 11 mm north and 7 mm east here; velocity in whole cm/s).  Everything
else goes as the link carries it.  It shows how much of a twin deviation below a
centimetre is the message's resolution: a sub-millimetre difference between two
trajectories moves a rounded GPS position by a whole step now and then, and the
filter takes a few per cent of each step.

The acceptance figures (canonical flight, faults included): attitude RMS <= 0.5 deg,
max <= 3 deg; velocity RMS <= 0.2 m/s; horizontal position RMS <= 0.5 m; vertical
<= 0.3 m; every scenario not lost and within 3 times the truth's deviation.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import sim_bridge.offline_estimation
from octo_common.hil import as_transmitted
from octo_common.metrics import flight_metrics
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from octo_common.sensor_samples import GpsSample
from sim_bridge.offline import fly

SCENARIOS = ["paper/r2468", "paper/r1467", "paper/r1357_staggered", "paper/r2468_half_r13"]
PROFILES = ("realistic_ekf", "realistic")


def _with_exact_gps(samples) -> list:
    """The samples as the link carries them, but each GPS sample as it was made (in
    order)."""
    out, others = [], []
    for sample in samples:
        if isinstance(sample, GpsSample):
            out += as_transmitted(others) + [sample]
            others = []
        else:
            others.append(sample)
    return out + as_transmitted(others)


def _fly(job):
    profile, name, duration, exact_gps = job
    if exact_gps:           # this worker process only: the estimator's input, replaced
        sim_bridge.offline_estimation.as_transmitted = _with_exact_gps
    params = load_params(profile=profile)
    t0 = time.perf_counter()
    flight = fly(load_scenario(name), params, duration_s=duration)
    return job, flight, time.perf_counter() - t0


def iris_accel_flight(duration) -> str:
    """The canonical flight in realistic_ekf with PX4 iris.sdf's accelerometer bias."""
    import shutil
    import tempfile
    from pathlib import Path

    import yaml

    from octo_common.config_files import params_dir
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp) / "params"
        shutil.copytree(params_dir(), directory,
                        ignore=shutil.ignore_patterns("__pycache__", "*.py"))
        path = directory / "sensors.yaml"
        data = yaml.safe_load(path.read_text())
        data["imu"]["accel"].update(turn_on_bias_sigma=0.196, random_walk=0.006)
        path.write_text(yaml.safe_dump(data))
        params = load_params(directory, profile="realistic_ekf")
        flight = fly(load_scenario("paper/fault_free", directory), params, duration_s=duration)
        e = flight_metrics(flight, params)["estimation"]
    return ("canonical flight with the iris accelerometer bias (0.196 m/s^2 turn-on, "
            f"0.006 random walk): attitude RMS {e['att_rms_deg']:.3f} deg, max "
            f"{e['att_max_deg']:.3f} deg (roll/pitch/yaw RMS {e['roll_rms_deg']:.3f} / "
            f"{e['pitch_rms_deg']:.3f} / {e['yaw_rms_deg']:.3f}), velocity RMS "
            f"{e['vel_rms_m_s']:.3f} m/s, position RMS {e['pos_horiz_rms_m']:.3f} m "
            f"horizontal, {e['pos_vert_rms_m']:.3f} m vertical")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="flights flown at once (processes)")
    ap.add_argument("--duration", type=float, default=None,
                    help="fly only the first S seconds (default: whole flights)")
    ap.add_argument("--iris-accel", action="store_true",
                    help="also fly the canonical flight with the iris accelerometer bias")
    ap.add_argument("--exact-gps", action="store_true",
                    help="also fly the realistic_ekf flights with the GPS samples unrounded "
                         "(a what-if: how much of the twin deviation is HIL_GPS's "
                         "resolution)")
    args = ap.parse_args()
    if args.iris_accel:
        print(iris_accel_flight(args.duration), flush=True)
    jobs = [(p, n, args.duration, False) for p in PROFILES
            for n in ["paper/fault_free", *SCENARIOS]]
    flights = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for (profile, name, _, _), flight, wall in pool.map(_fly, jobs):
            flights[profile, name] = flight
            print(f"flown {profile:14s} {name:24s} in {wall:6.1f} s", flush=True)
    exact = {}
    if args.exact_gps:
        jobs = [("realistic_ekf", n, args.duration, True)
                for n in ["paper/fault_free", *SCENARIOS]]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for (_, name, _, _), flight, wall in pool.map(_fly, jobs):
                exact[name] = flight
                print(f"flown {'realistic_ekf':14s} {name:24s} in {wall:6.1f} s, GPS "
                      "unrounded", flush=True)

    params = {p: load_params(profile=p) for p in PROFILES}
    print("\n## Estimation error against the truth (realistic_ekf)\n")
    print("| flight | att RMS (deg) | att max (deg) | roll/pitch/yaw RMS (deg) | vel RMS (m/s) "
          "| pos horiz RMS (m) | pos vert RMS (m) | alignment (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in ["paper/fault_free", *SCENARIOS]:
        m = flight_metrics(flights["realistic_ekf", name], params["realistic_ekf"])
        e = m["estimation"]
        print(f"| {name} | {e['att_rms_deg']:.3f} | {e['att_max_deg']:.3f} | "
              f"{e['roll_rms_deg']:.3f} / {e['pitch_rms_deg']:.3f} / {e['yaw_rms_deg']:.3f} | "
              f"{e['vel_rms_m_s']:.3f} | {e['pos_horiz_rms_m']:.3f} | {e['pos_vert_rms_m']:.3f} "
              f"| {e['alignment_s']:.1f} |")

    print("\n## Deviation from the fault-free twin: EKF against truth\n")
    print("| scenario | lost (ekf/truth) | dpos ekf (m) | dpos truth (m) | ratio "
          "| datt ekf (deg) | datt truth (deg) | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for name in SCENARIOS:
        row = {}
        for profile in PROFILES:
            row[profile] = flight_metrics(flights[profile, name], params[profile],
                                          flights[profile, "paper/fault_free"])
        ekf, truth = row["realistic_ekf"], row["realistic"]
        print(f"| {name} | {ekf['lost']}/{truth['lost']} | {ekf['max_dpos_m']:.5f} | "
              f"{truth['max_dpos_m']:.5f} | {ekf['max_dpos_m'] / truth['max_dpos_m']:.2f} | "
              f"{ekf['max_datt_deg']:.4f} | {truth['max_datt_deg']:.4f} | "
              f"{ekf['max_datt_deg'] / truth['max_datt_deg']:.2f} |")

    if exact:
        print("\n## The same, with the GPS samples unrounded (what-if)\n")
        print("| scenario | dpos ekf, GPS unrounded (m) | ratio to truth | datt ekf, GPS "
              "unrounded (deg) | ratio to truth |")
        print("|---|---|---|---|---|")
        for name in SCENARIOS:
            ekf = flight_metrics(exact[name], params["realistic_ekf"],
                                 exact["paper/fault_free"])
            truth = flight_metrics(flights["realistic", name], params["realistic"],
                                   flights["realistic", "paper/fault_free"])
            print(f"| {name} | {ekf['max_dpos_m']:.5f} | "
                  f"{ekf['max_dpos_m'] / truth['max_dpos_m']:.2f} | "
                  f"{ekf['max_datt_deg']:.4f} | "
                  f"{ekf['max_datt_deg'] / truth['max_datt_deg']:.2f} |")

    print("\n## FDI false alarms in the fault-free twin\n")
    for profile in PROFILES:
        m = flight_metrics(flights[profile, "paper/fault_free"], params[profile])
        print(f"- {profile}: {m['fdi_false_alarms']}")


if __name__ == "__main__":
    main()
