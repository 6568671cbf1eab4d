"""``octo-autopilot``: the flight-controller process."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from autopilot.flight_controller import FlightController
from octo_common.cli import (
    OneLineParser,
    guarded,
    host_arg,
    host_port_arg,
    load_key_argument,
    port_arg,
    positive_arg,
    warn_if_exposed,
)
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from octo_common.sitl_config import load_sitl


def parse_gcs_ports(text: str) -> list[tuple[int, str, int]]:
    """``LOCAL:REMOTE[,LOCAL:REMOTE...]`` or ``LOCAL:HOST:REMOTE``; empty: no GCS link."""
    links = []
    for item in filter(None, text.split(",")):
        parts = item.split(":")
        try:
            if len(parts) == 2:
                links.append((int(parts[0]), "127.0.0.1", int(parts[1])))
            elif len(parts) == 3:
                links.append((int(parts[0]), parts[1], int(parts[2])))
            else:
                raise ValueError
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected LOCAL:REMOTE or LOCAL:HOST:REMOTE, got {item!r}") from None
    return links


def add_common_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--params", metavar="DIR", help="parameter directory (default: shipped)")
    ap.add_argument("--profile", help="plant profile the vehicle facts come from "
                                      "(default: the scenario's, else paper)")
    ap.add_argument("--scenario", help="fly this scenario's setpoint schedule after arming")
    ap.add_argument("--twin", action="store_true",
                    help="fly the scenario's fault-free twin (the same flight without faults)")
    ap.add_argument("--lockstep", action="store_true",
                    help="run on the simulator's clock, one step per state")
    ap.add_argument("--duration", type=positive_arg, metavar="S",
                    help="stop after S seconds of vehicle time (default: the scenario's)")
    ap.add_argument("--rate", type=positive_arg, metavar="HZ",
                    help="control-loop rate (default: rate_hz of params/controller.yaml, "
                         "400; up to the plant's physics rate, 1000)")
    ap.add_argument("--busy-wait", action="store_true",
                    help="in real time, spin on the clock for the whole period instead of "
                         "sleeping until realtime.spin_s before it: one CPU fully used, and "
                         "no wake for the host to delay (docs/performance.md)")
    ap.add_argument("--log", metavar="FILE.csv", help="stream one CSV row per control step")
    ap.add_argument("--stats-json", metavar="FILE", help="write timing statistics at exit")
    ap.add_argument("--tlog-dir", metavar="DIR",
                    help="write a telemetry log (.tlog, both directions of the GCS links) "
                         "per flight, from arming to disarming, into DIR")


def status_mode(quiet: bool, lines: bool, stream) -> str:
    """The live status line: off with --quiet, plain lines with --status-lines, else
    rewritten in place on a terminal (and off when the output is not one)."""
    if quiet:
        return "off"
    if lines:
        return "lines"
    return "tty" if stream.isatty() else "off"


@guarded
def main(argv=None) -> int:
    """The flight controller: SMC allocation on a fixed-rate loop, MAVLink to the
    simulator and to ground stations."""
    ap = OneLineParser(prog="octo-autopilot", description=main.__doc__)
    add_common_arguments(ap)
    ap.add_argument("--sim", metavar="HOST:PORT", type=host_port_arg,
                    help="the simulator (default: params/sitl.yaml)")
    ap.add_argument("--sim-local-port", type=port_arg, default=0, metavar="PORT",
                    help="local port of the simulator link (default: any free one)")
    ap.add_argument("--gcs-ports", metavar="LOCAL:REMOTE,...", type=parse_gcs_ports,
                    help="GCS links (default: gcs_links of params/sitl.yaml; '' for none)")
    ap.add_argument("--bind", default="127.0.0.1", type=host_arg,
                    help="local address of every link (default loopback)")
    ap.add_argument("--param-file", metavar="FILE",
                    help="keep the MAVLink parameters that differ from the defaults in FILE "
                         "(NAME: value lines): read at start, saved after every accepted "
                         "PARAM_SET; an unusable file leaves every parameter at its default "
                         "with a warning (default: none, changes last until exit)")
    ap.add_argument("--signing-key", metavar="FILE",
                    help="MAVLink 2 signing key file ('passphrase TEXT' or 'key HEX'): what "
                         "changes the vehicle is then acted on only when signed with it, and "
                         "every frame sent is signed (default: no signing)")
    ap.add_argument("--signing-trusted-port", type=port_arg, metavar="PORT",
                    help="take SETUP_SIGNING (key set-up) only on the GCS link with this "
                         "local port; the key it sets is saved to --signing-key")
    ap.add_argument("--signing-strict", action="store_true",
                    help="with a key, drop unsigned read-only requests too (parameter and "
                         "mission reads); telemetry is sent either way")
    ap.add_argument("--sim-signing-key", metavar="FILE",
                    help="sign the simulator link with this key file (as --signing-key) and "
                         "take only signed frames from the simulator (octo-sim --signing-key "
                         "with the same key)")
    ap.add_argument("--quiet", action="store_true",
                    help="no live status line (shown by default on a terminal)")
    ap.add_argument("--status-lines", action="store_true",
                    help="print the status as a plain line twice a second even when the "
                         "output is not a terminal (octo-sitl shows them)")
    args = ap.parse_args(argv)
    sim_key = load_key_argument("--sim-signing-key", args.sim_signing_key)
    sitl = load_sitl(args.params)
    scenario = load_scenario(args.scenario, args.params) if args.scenario else None
    if args.twin:
        if scenario is None:
            ap.error("--twin needs --scenario")
        scenario = scenario.fault_free_twin()
    profile = args.profile or (scenario.profile if scenario else "paper")
    params = load_params(args.params, profile=profile, rate_hz=args.rate)
    if args.busy_wait:          # the scheduler spins whenever a deadline is this close
        sitl = dataclasses.replace(sitl, spin_s=params.controller.period_s)
    warn_if_exposed("octo-autopilot", args.bind)
    fc = FlightController(params, sitl, scenario=scenario, lockstep=args.lockstep,
                          sim_endpoint=args.sim, gcs_ports=args.gcs_ports, bind=args.bind,
                          log_path=args.log, stats_path=args.stats_json,
                          duration_s=args.duration, sim_local_port=args.sim_local_port,
                          param_file=args.param_file, tlog_dir=args.tlog_dir,
                          signing_key_file=args.signing_key,
                          signing_trusted_port=args.signing_trusted_port,
                          signing_strict=args.signing_strict, sim_signing_key=sim_key,
                          status=status_mode(args.quiet, args.status_lines, sys.stdout))
    return fc.run()


if __name__ == "__main__":
    sys.exit(main())
