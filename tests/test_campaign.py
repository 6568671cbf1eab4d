"""Campaigns (octo-campaign): the spec's one-line errors, seeding (a flight planned alone
is the same flight; a replay with octo-sim offline gives its row's numbers), the store
after a SIGKILL and a resume, and a run on a real Dask scheduler with two workers
against the in-process run, row for row.  Short flights (1 s) keep it cheap."""

from __future__ import annotations

import dataclasses
import json
import os
import random
import shlex
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from octo_common.params import load_params
from sim_bridge.campaign.cli import main as campaign_main
from sim_bridge.campaign.engine import job_scenario
from sim_bridge.campaign.plan import job_at, plan
from sim_bridge.campaign.replay import job_from_row, write_replay
from sim_bridge.campaign.report import build_report
from sim_bridge.campaign.runner import run_campaign
from sim_bridge.campaign.spec import load_spec
from sim_bridge.campaign.store import RESULT_NAMES, CampaignStore, store_path
from sim_bridge.offline import fly

#: the tests share the module's reference campaign: one pytest-xdist worker runs them all
pytestmark = pytest.mark.xdist_group("test_campaign")

ROOT = Path(__file__).resolve().parent.parent

#: 2 seeds x 2 failure cases x 4 variants: 16 flights of 1 s (12 while controller.yaml
#: has no allocation.method), on the realistic profile (motor lag, noise, ground), so
#: that every drawn input matters: the model error (motor time constant too), the gust
#: power, a random set failing partially and staggered, a variant with a controller
#: override (flown from a copy of the parameters when replayed) and one without FDI.
SPEC = """\
description: "the test campaign"
seed: 5
seeds: 2
manoeuvre: hover
duration_s: 1.0
profiles: [realistic]
failures:
  - {sets: [[2, 4, 6, 8]], t: 0.4}
  - {random_sets_of: 2, draws: 1, t: [0.3, 0.5], kind: partial, effectiveness: [0.2, 0.8],
     stagger_s: 0.2}
gusts: {power: [0.0005, 0.002]}
model_error: {mass: 0.2, inertia: 0.2, arm_length: [0.9, 1.1], motor_time_constant: 0.2}
variants:
  paper: {}
  fdi_off: {fdi: off}
  rho8: {controller: {sliding_mode.rho: 8.0}}
  constrained: {controller: {allocation.method: constrained}}
"""
#: how a row was flown, not what it is
NOT_RESULTS = ("run", "wall_s", "worker")


def write_spec(directory: Path, text: str = SPEC, name: str = "test_campaign") -> Path:
    path = directory / f"{name}.yaml"
    path.write_text(text)
    return path


def results(out_dir: Path) -> list[tuple]:
    db = sqlite3.connect(store_path(out_dir))
    try:
        return db.execute(f"SELECT {', '.join(RESULT_NAMES)} FROM flights "
                          "ORDER BY flight").fetchall()
    finally:
        db.close()


def campaign_argv(spec: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sim_bridge.campaign.cli", str(spec), "--out", str(out),
            "--no-report", "--progress-interval", "0", *extra]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The test campaign flown in this process: (spec path, campaign directory)."""
    root = tmp_path_factory.mktemp("campaign")
    spec = write_spec(root)
    out = root / "in_process"
    summary = run_campaign(load_spec(str(spec)), out, workers=0, stream=open(os.devnull, "w"))
    assert summary.complete and summary.errors == 0
    return spec, out


# ------------------------------------------------------------------ the spec

BAD = {
    "unknown key": ("seeds: 2\n", "seedz: 2\n", "seedz: unknown key"),
    "kind": ("t: 0.4}", "t: 0.4, kind: broken}", "failures[0].kind: must be one of off"),
    "two forms": ("{sets: [[2, 4, 6, 8]], t: 0.4}", "{sets: [[1]], all_sets_of: 2, t: 0.4}",
                  "failures[0]: give exactly one of"),
    "rotor": ("[[2, 4, 6, 8]]", "[[2, 4, 6, 9]]", "failures[0].sets[0]: rotor must be"),
    "late fault": ("t: 0.4}", "t: 1.5}", "failures[0].t: must be <= 1"),
    "stagger": ("stagger_s: 0.2", "stagger_s: 0.9", "failures[1].stagger_s: the last rotor"),
    "model error": ("mass: 0.2", "mass: 1.5", "model_error.mass: must be < 1"),
    "fdi": ("fdi: off}", "fdi: sometimes}", "variants.fdi_off.fdi: must be one of"),
    "profile": ("[realistic]", "[nosuch]", "profiles[0]: no such profile"),
    "seeds": ("seeds: 2", "seeds: 0", "seeds: must be >= 1"),
    "effectiveness": ("kind: partial, effectiveness: [0.2, 0.8]",
                      "kind: partial, effectiveness: [0.8, 0.2]",
                      "failures[1].effectiveness: expected [low, high]"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_a_bad_spec_is_one_line_naming_the_key(case, tmp_path, capsys):
    old, new, expected = BAD[case]
    assert old in SPEC
    spec = write_spec(tmp_path, SPEC.replace(old, new, 1))
    assert campaign_main([str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {spec}: ") and expected in err, err
    assert "\n" not in err
    assert not (tmp_path / "out").exists()


def test_a_bad_spec_exits_2_from_the_command_line(tmp_path):
    spec = write_spec(tmp_path, SPEC.replace("seeds: 2", "seeds: two"))
    out = subprocess.run(campaign_argv(spec, tmp_path / "out"), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        f"error: {spec}: seeds: expected an integer, got the string 'two'"]


def test_the_shipped_campaigns_load():
    for name, flights in (("quick", 12), ("paper_seeds", 1200), ("coverage", 486)):
        assert load_spec(name).n_flights == flights


# ------------------------------------------------------------------- seeding

def test_a_flight_planned_alone_is_the_same_flight(tmp_path):
    spec = load_spec(str(write_spec(tmp_path)))
    jobs = plan(spec)
    assert len(jobs) == spec.n_flights == 16
    assert [job_at(spec, i) for i in (15, 3, 8)] == [jobs[15], jobs[3], jobs[8]]
    assert plan(load_spec(str(write_spec(tmp_path)))) == jobs
    # the variants of a case fly the same faults, gusts and model error
    by_case = {}
    for job in jobs:
        by_case.setdefault((job.replicate, job.failure_entry), set()).add(
            (job.faults, job.seed, job.plant_key))
    assert all(len(v) == 1 for v in by_case.values())
    # the two replicates differ; another campaign seed draws other values
    assert jobs[0].seed != jobs[8].seed and jobs[0].mass_scale != jobs[8].mass_scale
    other = plan(load_spec(str(write_spec(tmp_path, SPEC.replace("seed: 5", "seed: 6"),
                                          "other"))))
    assert other[0].seed != jobs[0].seed and other[4].faults != jobs[4].faults
    # the random pair fails partially, one rotor after the other
    (t1, r1, kind, w), (t2, r2, _, _) = jobs[4].faults
    assert kind == "effectiveness" and 0.2 <= w <= 0.8 and abs(t2 - t1 - 0.2) < 1e-12
    assert 0.3 <= t1 <= 0.5 and r1 != r2


def test_model_error_of_arm_and_motor_lag_reaches_the_plant_only():
    params = load_params(profile="realistic")
    plant = dataclasses.replace(params.plant, arm_length_scale=1.1,
                                motor_time_constant_scale=0.5)
    scaled = dataclasses.replace(params, plant=plant)
    assert scaled.plant_vehicle.L == params.vehicle.L * 1.1
    assert scaled.plant_vehicle.motor_time_constant_s == 0.015
    assert scaled.vehicle is params.vehicle


def test_the_fdi_off_flies_as_if_every_rotor_were_healthy(tmp_path):
    spec = load_spec(str(write_spec(tmp_path)))
    job = next(j for j in plan(spec) if j.variant == "fdi_off")
    params = load_params(profile="paper")
    off = fly(job_scenario(job), params, job.seed, fdi_mode="off")
    on = fly(job_scenario(job), params, job.seed)
    assert all(off.log[f"w_est{i}"].min() == 1.0 for i in range(1, 9))
    assert on.log["w_est2"][-1] < 0.05


# ---------------------------------------------------- the store and the replay

def test_the_store_has_every_flight_and_pandas_reads_it(reference):
    _, out = reference
    pandas = pytest.importorskip("pandas")
    frame = pandas.read_sql("SELECT * FROM flights", sqlite3.connect(out / "campaign.sqlite"))
    store = CampaignStore.open_existing(out)
    skipped = store.meta()["skipped_variants"]
    store.close()
    flown = 16 - 4 * len(skipped)
    assert len(frame) == flown and sorted(frame["flight"]) == sorted(set(frame["flight"]))
    assert set(skipped) <= {"constrained"}
    if skipped:
        assert "allocation.method: unknown key" in skipped["constrained"]
    assert (frame["status"] == "ok").all()
    assert frame["max_dpos_m"].notna().all() and frame["fdi_latency_max_s"].notna().any()


def test_a_replay_gives_the_numbers_of_its_row(reference):
    _, out = reference
    store = CampaignStore.open_existing(out)
    rows = {r["flight"]: r for r in store.rows()}
    store.close()
    # a partial staggered pair with the variant that overrides the controller, and r2468
    # without FDI, both with their drawn gusts and model error
    for index in (6, 9):
        row = rows[index]
        command = write_replay(out, job_from_row(row))
        argv = shlex.split(command)
        assert argv[:2] == ["octo-sim", "offline"] and "--seed" in argv
        assert ("--params" in argv) == (row["variant"] == "rho8")
        assert ("--fdi-mode" in argv) == (row["variant"] == "fdi_off")
        done = subprocess.run([sys.executable, "-m", "sim_bridge.cli", *argv[1:]],
                              capture_output=True, text=True, timeout=120, check=True)
        metrics = json.loads(done.stdout)
        assert metrics["seed"] == row["seed"]
        # the row was flown in a batch (numpy's arithmetic, in the scalar code's order but
        # for the SMC's and the allocation's products): its numbers are the flight alone
        # to 1e-9 (m, deg, rad/s, s), its counts and verdicts exactly
        for key in ("max_dpos_m", "max_datt_deg", "max_omega", "rms_track_pos_m"):
            assert metrics[key] == pytest.approx(row[key], rel=0, abs=1e-9), key
        assert metrics["final_pos"] == pytest.approx(
            [row["final_x"], row["final_y"], row["final_z"]], rel=0, abs=1e-9)
        assert metrics["saturated_s"] == row["saturated_s"]
        assert metrics["lost"] == bool(row["lost"])
        assert metrics["fdi_latency_s"] == json.loads(row["fdi_latency_s"])
        assert metrics["fdi_false_alarms"]["episodes"] == row["fdi_false_alarms"]


def test_the_batched_engine_gives_the_rows_of_flights_flown_one_by_one(reference):
    """run_batch flies the jobs it can together (here every variant but the constrained
    allocation, flown alone) and gives each job the row fly_job gives it: the same
    verdicts, counts and latencies, the numbers to 1e-9."""
    from sim_bridge.campaign.engine import fly_job, group_key, run_batch
    spec, _ = reference
    jobs = [job for job in plan(load_spec(str(spec))) if job.variant != "constrained"
            or group_key(job) is None]
    assert sum(group_key(job) is not None for job in jobs) >= 8
    batched = run_batch(jobs)
    for job, row in zip(jobs, batched):
        alone = fly_job(job)
        assert row.keys() == alone.keys()
        for key, value in alone.items():
            if key in NOT_RESULTS:
                continue
            if isinstance(value, float) and key not in ("saturated_s", "fdi_latency_max_s"):
                assert row[key] == pytest.approx(value, rel=0, abs=1e-9), (job.index, key)
            else:
                assert row[key] == value, (job.index, key)


def test_a_group_is_flown_in_parts_that_count_the_twins_they_share(reference):
    """A group larger than the flights flown at once is split in order into parts, each
    at most that many flights with the twins its jobs share; flown in parts, the rows are
    those of the group flown whole."""
    from sim_bridge.campaign.engine import group_key, group_parts, run_batch
    spec, _ = reference
    jobs = [job for job in plan(load_spec(str(spec))) if group_key(job) is not None
            and job.variant == "paper"]
    assert len(jobs) == 4 and len({job.twin_key for job in jobs}) == 2
    # two seeds, two failure cases each: a part of three flights holds one seed's pair
    assert [jobs[0].twin_key, jobs[2].twin_key] == [jobs[1].twin_key, jobs[3].twin_key]
    assert group_parts(jobs, 3) == [[0, 1], [2, 3]]
    assert group_parts(jobs, 2) == [[0], [1], [2], [3]]
    for limit in (2, 3, 4, 5, 6):
        parts = group_parts(jobs, limit)
        assert [i for part in parts for i in part] == list(range(len(jobs)))
        for part in parts:
            twins = {jobs[i].twin_key for i in part if jobs[i].twin and jobs[i].faults}
            assert len(part) + len(twins) <= limit
    assert group_parts(jobs, 6) == [[0, 1, 2, 3]]
    assert group_parts([], 6) == []
    whole, in_parts = run_batch(jobs), run_batch(jobs, max_flown=2)
    for a, b in zip(whole, in_parts):
        assert {k: v for k, v in a.items() if k not in NOT_RESULTS} == \
            {k: v for k, v in b.items() if k not in NOT_RESULTS}


def test_the_report_has_its_figures_and_replay_commands(reference):
    _, out = reference
    page, lines = build_report(out, worst=3)
    text = page.read_text()
    for figure in ("survival_by_failures.png", "survival_by_variant.png", "deviation.png",
                   "fdi_latency.png", "coverage.png"):
        assert (page.parent / figure).stat().st_size > 1000
        assert figure in text
    assert text.count("octo-sim offline") >= 3
    assert lines[0].startswith("campaign test_campaign: ")
    assert any("octo-sim offline" in line for line in lines)


# ----------------------------------------------------------- real processes

def test_a_campaign_killed_at_a_random_moment_resumes_without_loss(reference, tmp_path):
    """SIGKILL at a random moment after the first stored batch; the resumed run flies
    exactly the missing flights, and the store ends equal to the uninterrupted run's.
    (In process, --workers 0: a local Dask cluster's start would cost more than the
    flights; the store and the resume are the same code either way.)"""
    spec, ref = reference
    out = tmp_path / "killed"
    argv = campaign_argv(spec, out, "--workers", "0", "--batch-size", "2")
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if store_path(out).exists() and _count(out) >= 1:
                break
            time.sleep(0.05)
        time.sleep(random.uniform(0.0, 1.0))
        assert proc.poll() is None, "the campaign ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    before = {r["flight"]: r for r in _rows(out)}
    total = len(results(ref))
    assert 1 <= len(before) < total
    done = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    after = {r["flight"]: r for r in _rows(out)}
    assert results(out) == results(ref)
    for flight, row in before.items():           # nothing stored before was flown again
        assert after[flight] == row and row["run"] == 1
    resumed = {f for f, r in after.items() if r["run"] == 2}
    assert resumed == set(after) - set(before)
    store = CampaignStore.open_existing(out)
    runs = store.runs()
    store.close()
    assert runs[1]["flown"] == total - len(before) and runs[1]["duplicates"] == 0
    assert f"{len(before)} already stored" in done.stderr


def _count(out: Path) -> int:
    try:
        db = sqlite3.connect(store_path(out), timeout=5)
        try:
            return db.execute("SELECT COUNT(*) FROM flights").fetchone()[0]
        finally:
            db.close()
    except sqlite3.OperationalError:          # the table is not made yet
        return 0


def _rows(out: Path) -> list[dict]:
    store = CampaignStore.open_existing(out)
    try:
        return store.rows()
    finally:
        store.close()


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli() -> list[str]:
    beside = Path(sys.executable).with_name("dask")
    return [str(beside)] if beside.exists() else [sys.executable, "-m", "dask"]


def test_a_dask_cluster_gives_the_store_of_the_local_run(reference, tmp_path):
    """A real dask scheduler and two dask workers on loopback fly the campaign, one worker
    is SIGKILLed once it has stored a flight (the batch it was flying is flown again by
    the other); the store equals the in-process run's row for row."""
    pytest.importorskip("distributed")
    spec, ref = reference
    port = _free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = _dask_cli()
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    campaign = None
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [*dask, "worker", address, "--nthreads", "1", "--no-dashboard", "--no-nanny",
                 "--host", "127.0.0.1", "--name", f"w{i}", "--local-directory",
                 str(tmp_path / f"w{i}")], stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, start_new_session=True))
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        out = tmp_path / "dask"
        campaign = subprocess.Popen(campaign_argv(spec, out, "--scheduler", address,
                                                  "--batch-size", "1"),
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True, start_new_session=True)
        doomed = procs[2]
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and campaign.poll() is None:
            if store_path(out).exists() and _count(out) and any(
                    r["worker"].endswith(f":{doomed.pid}") for r in _rows(out)):
                break
            time.sleep(0.1)
        stored_at_kill = _count(out)
        doomed.send_signal(signal.SIGKILL)
        _, err = campaign.communicate(timeout=300)
        assert campaign.returncode == 0, err
        assert f"Dask cluster at {address}" in err
    finally:
        if campaign is not None and campaign.poll() is None:
            os.killpg(campaign.pid, signal.SIGKILL)
            campaign.wait()
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert results(out) == results(ref)
    workers = {r["worker"] for r in _rows(out)}
    assert len(workers) == 2, workers
    assert stored_at_kill < len(results(ref))
