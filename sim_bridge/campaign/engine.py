"""The seam between a campaign and whatever flies its flights: ``run_batch(jobs) -> rows``.

A batch is a list of :class:`~sim_bridge.campaign.plan.Job`; the engine returns one
result row per job, in order, each the job's inputs and its metrics (the columns of
:mod:`sim_bridge.campaign.store`).  A batch goes to one worker as one task, so an
engine must be pure: the same jobs give the same rows (but ``wall_s`` and ``worker``),
and flying a batch twice (a retried task) does no harm.

:func:`run_batch` flies the jobs that can be flown together (the same profile, variant,
FDI mode and manoeuvre, on the truth with eq. 42: :func:`sim_bridge.batch.runner.
batchable`) at once, with their fault-free twins (one per twin key) in the same batch,
through :func:`sim_bridge.batch.runner.fly_batch_metrics`, whose metrics are
``octo-sim offline``'s streamed; each other job (on the EKF, the constrained allocation)
is flown alone by :func:`fly_job`, with the in-process runner
(:func:`sim_bridge.offline.fly`) and :func:`octo_common.metrics.flight_metrics`.  A group
that fails as a whole is flown job by job instead, so that each flight gets its own row
or error.  A batched flight's row is the flight alone to 1e-9 (``tests/
test_batch_runner.py``) and does not depend on the other flights of its batch; its
``wall_s`` is its share of the group's time.

The parameters of a job are built in memory from the shipped files: the profile, the
variant's overrides merged into ``controller.yaml``, the job's plant scales and gust
power on the profile's plant (the controller keeps the nominal vehicle).
:mod:`sim_bridge.campaign.replay` writes the same parameters as files for
``octo-sim offline``, which then gives the same numbers.

Owns: flying a batch of jobs and turning each flight into a result row.
Must not: plan, store or report; keep state between batches beyond caches of pure values.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import os
import socket
import time
from collections import OrderedDict
from collections.abc import Sequence

from autopilot.control.sliding_surface import design_controller
from octo_common.config_files import params_dir, read_yaml
from octo_common.flight_log import AUTHORITY_NAMES
from octo_common.metrics import flight_metrics
from octo_common.params import Params, load_params, parse_controller
from octo_common.scenario import Scenario
from sim_bridge.batch.runner import batchable, fly_batch_metrics
from sim_bridge.offline import fly

from .plan import Job

#: store column -> key of the metrics' ``estimation`` block (flights on the EKF)
ESTIMATION_COLUMNS = {"est_att_rms_deg": "att_rms_deg", "est_att_max_deg": "att_max_deg",
                      "est_vel_rms_m_s": "vel_rms_m_s", "est_pos_horiz_rms_m": "pos_horiz_rms_m",
                      "est_pos_vert_rms_m": "pos_vert_rms_m"}
#: Twins kept per batch (flights of one replicate, profile and variant share one, and a
#: batch has them one group after another); a 95 s twin's log is about 20 MB.
TWIN_CACHE = 2


# ------------------------------------------------------------------ parameters

@functools.lru_cache(maxsize=16)
def _base_params(profile: str) -> Params:
    return load_params(profile=profile)


@functools.lru_cache(maxsize=1)
def _controller_file() -> dict:
    return read_yaml(params_dir() / "controller.yaml")


def controller_data(overrides: tuple) -> dict:
    """``controller.yaml``'s contents with a variant's dotted-key overrides merged in."""
    data = copy.deepcopy(_controller_file())
    for dotted, value in overrides:
        *parents, leaf = dotted.split(".")
        node = data
        for part in parents:
            child = node.get(part)
            if not isinstance(child, dict):
                child = node[part] = {}
            node = child
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return data


@functools.lru_cache(maxsize=16)
def variant_controller(overrides: tuple):
    """The controller parameters of a variant; a :class:`ConfigError` when
    ``controller.yaml`` does not take its overrides (a key it does not have yet)."""
    if not overrides:
        return _base_params("paper").controller
    keys = ", ".join(k for k, _ in overrides)
    return parse_controller(controller_data(overrides),
                            f"{params_dir() / 'controller.yaml'} with {keys}")


def job_params(job: Job) -> Params:
    base = _base_params(job.profile)
    plant = base.plant
    plant = dataclasses.replace(
        plant, gusts=dataclasses.replace(plant.gusts, power=job.gust_power),
        mass_scale=job.mass_scale, inertia_scale=job.inertia_scale,
        arm_length_scale=job.arm_length_scale,
        motor_time_constant_scale=job.motor_time_constant_scale)
    controller = variant_controller(job.controller) if job.controller else base.controller
    return dataclasses.replace(base, plant=plant, controller=controller)


@functools.lru_cache(maxsize=16)
def _design(profile: str, overrides: tuple):
    params = _base_params(profile)
    controller = variant_controller(overrides) if overrides else params.controller
    return design_controller(params.vehicle, controller)


def job_scenario(job: Job, faults: bool = True) -> Scenario:
    name = f"flight_{job.index:05d}"
    return Scenario(name=name, path=params_dir(), description=job.failure,
                    duration_s=job.duration_s, profile=job.profile, seed=job.seed,
                    setpoints=job.setpoints, faults=job.fault_events if faults else ())


# ---------------------------------------------------------------------- flying

def _number(value):
    """A metric as the store keeps it: a finite float, or None."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def metrics_row(metrics: dict) -> dict:
    """``octo-sim offline``'s metrics JSON flattened into the store's metric columns."""
    latencies = metrics["fdi_latency_s"]
    known = [f for f in latencies if f["effectiveness"] is not None]
    detected = [f["latency_s"] for f in known if f["latency_s"] is not None]
    alarms = metrics["fdi_false_alarms"]
    authority = metrics["allocation_authority_s"]
    twin = metrics.get("twin")
    row = {
        "status": "ok",
        "error": None,
        "lost": int(bool(metrics["lost"])),
        "lost_reason": metrics["lost_reason"],
        "max_dpos_m": _number(metrics["max_dpos_m"]),
        "max_datt_deg": _number(metrics["max_datt_deg"]),
        "max_omega": _number(metrics["max_omega"]),
        "saturated_s": _number(metrics["saturated_s"]),
        "fdi_latency_max_s": max(detected) if detected else None,
        "fdi_undetected": len(known) - len(detected),
        "fdi_latency_s": json.dumps(latencies),
        "fdi_false_alarms": int(alarms["episodes"]),
        "fdi_false_alarm_s": _number(alarms["seconds"]),
        "fdi_lowest_healthy": _number(alarms["lowest_healthy_estimate"]),
        "rms_track_pos_m": _number(metrics["rms_track_pos_m"]),
        "final_x": _number(metrics["final_pos"][0]),
        "final_y": _number(metrics["final_pos"][1]),
        "final_z": _number(metrics["final_pos"][2]),
        "twin_lost": int(bool(twin["lost"])) if twin else None,
    }
    for name in AUTHORITY_NAMES:
        row[f"authority_{name}_s"] = _number(authority.get(name, 0.0))
    estimation = metrics.get("estimation") or {}
    for column, key in ESTIMATION_COLUMNS.items():
        row[column] = _number(estimation.get(key))
    return row


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def fly_job(job: Job, twins: OrderedDict | None = None) -> dict:
    """Fly one job (and its twin, unless ``twins`` has it) and return its row.  A flight
    that raises is a row with ``status`` error and the exception, not a failed batch."""
    t0 = time.perf_counter()
    try:
        params = job_params(job)
        design = _design(job.profile, job.controller)
        scenario = job_scenario(job)
        flight = fly(scenario, params, job.seed, design, fdi_mode=job.fdi_mode)
        twin = None
        if job.twin and job.faults:
            key = job.twin_key
            twin = twins.get(key) if twins is not None else None
            if twin is None:
                twin = fly(job_scenario(job, faults=False), params, job.seed, design,
                           fdi_mode=job.fdi_mode)
                if twins is not None:
                    twins[key] = twin
                    while len(twins) > TWIN_CACHE:
                        twins.popitem(last=False)
        row = metrics_row(flight_metrics(flight, params, twin))
    except Exception as exc:                       # recorded, not raised
        row = {"status": "error", "error": f"{type(exc).__name__}: {exc}"[:500]}
    return job.inputs() | row | {"wall_s": round(time.perf_counter() - t0, 4),
                                 "worker": _worker()}


#: The most flights (twins included) flown at once; a larger group is flown in parts.
#: A group's cost per flight falls with its size (the fixed cost of a period's array
#: operations is shared by more flights) and its memory grows with it: a worker flying
#: batches of 2,500 jobs (3,125 flights with their twins) peaked at 1.1 GB of resident
#: memory (`bench_campaign.py --seeds 2500`).
MAX_FLOWN_AT_ONCE = 4000


def flown_at_once(spec) -> bool:
    """Whether every flight of the campaign ``spec`` can be flown in a group (each
    profile with each variant whose overrides ``controller.yaml`` takes)."""
    for profile in spec.profiles:
        for variant in spec.variants:
            try:
                if not _batchable(profile, variant.controller):
                    return False
            except Exception:                      # a skipped variant flies nothing
                continue
    return True


@functools.lru_cache(maxsize=64)
def _batchable(profile: str, overrides: tuple) -> bool:
    base = _base_params(profile)
    controller = variant_controller(overrides) if overrides else base.controller
    return batchable(dataclasses.replace(base, controller=controller)) is None


def group_key(job: Job) -> tuple | None:
    """Jobs with equal keys can be flown at once (None: this one flies alone)."""
    try:
        if not _batchable(job.profile, job.controller):
            return None
    except Exception:                              # fly_job records why it cannot fly
        return None
    return (job.profile, repr(job.controller), job.fdi_mode, job.manoeuvre, job.duration_s,
            repr(job.setpoints))


def fly_group(jobs: Sequence[Job]) -> list[dict]:
    """Fly jobs of one :func:`group_key` at once, with their twins; one row per job."""
    t0 = time.perf_counter()
    scenarios, params, seeds = [], [], []
    for job in jobs:
        scenarios.append(job_scenario(job))
        params.append(job_params(job))
        seeds.append(job.seed)
    twin_of: dict = {}
    twins: list = []
    for job in jobs:
        if job.twin and job.faults:
            key = job.twin_key
            if key not in twin_of:
                twin_of[key] = len(scenarios)
                scenarios.append(job_scenario(job, faults=False))
                params.append(job_params(job))
                seeds.append(job.seed)
            twins.append(twin_of[key])
        else:
            twins.append(None)
    twins += [None] * (len(scenarios) - len(jobs))
    first = jobs[0]
    metrics = fly_batch_metrics(scenarios, params, twins, seeds,
                                _design(first.profile, first.controller),
                                fdi_mode=first.fdi_mode)
    share = round((time.perf_counter() - t0) / len(jobs), 4)
    worker = _worker()
    return [job.inputs() | metrics_row(m) | {"wall_s": share, "worker": worker}
            for job, m in zip(jobs, metrics)]


def group_parts(jobs: Sequence[Job], max_flown: int = MAX_FLOWN_AT_ONCE) -> list[list[int]]:
    """The jobs of one group split, in order, into parts of at most ``max_flown`` flights
    each, counting the fault-free twins a part flies (one per twin key, shared by the
    part's jobs that name it, as :func:`fly_group` flies them); indices into ``jobs``."""
    parts: list[list[int]] = [[]]
    twin_keys: set = set()
    flown = 0
    for i, job in enumerate(jobs):
        key = job.twin_key if job.twin and job.faults else None
        cost = 1 + (key is not None and key not in twin_keys)
        if parts[-1] and flown + cost > max_flown:
            parts.append([])
            twin_keys, flown = set(), 0
            cost = 1 + (key is not None)
        parts[-1].append(i)
        flown += cost
        if key is not None:
            twin_keys.add(key)
    return parts if parts[-1] else []


def run_batch(jobs: Sequence[Job], max_flown: int = MAX_FLOWN_AT_ONCE) -> list[dict]:
    """Fly a batch of jobs: together where they can be (:func:`fly_group`, at most
    ``max_flown`` flights at once), else one after another (:func:`fly_job`); one row per
    job, in order."""
    rows: list = [None] * len(jobs)
    groups: dict = {}
    twins: OrderedDict = OrderedDict()
    for pos, job in enumerate(jobs):
        key = group_key(job)
        if key is None:
            rows[pos] = fly_job(job, twins)
        else:
            groups.setdefault(key, []).append(pos)
    for positions in groups.values():
        for indices in group_parts([jobs[p] for p in positions], max_flown):
            part = [positions[i] for i in indices]
            group = [jobs[p] for p in part]
            try:
                flown = fly_group(group)
            except Exception:                      # each flight its own row or error
                flown = [fly_job(job, twins) for job in group]
            for p, row in zip(part, flown):
                rows[p] = row
    return rows
