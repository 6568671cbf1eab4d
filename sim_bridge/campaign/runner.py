"""Flying a campaign: plan it, skip what the store has, send the rest out in batches,
store the rows as batches finish.

Owns: the order of a campaign run (store, plan, batches, executor, progress).
Must not: fly a flight itself (the engine does) or know the store's SQL.
"""

from __future__ import annotations

import contextlib
import math
import sys
from dataclasses import dataclass, field

from octo_common.config_files import ConfigError

from . import engine as default_engine
from .executors import DaskExecutor, InProcessExecutor, dask_available
from .plan import plan
from .progress import Progress
from .spec import CampaignSpec
from .store import CampaignStore

#: A batch is sized to take about this long on one worker (a killed campaign loses at
#: most the batches out at the time) ...
BATCH_TARGET_S = 300.0
#: ... and there are at least this many batches per worker (for balance) ...
BATCHES_PER_WORKER = 4
MAX_BATCH = 500
#: ... or, where every flight flies in a group (a worker flies them at once), this many
#: batches and flights: a group's cost per flight falls with its size, as the fixed cost
#: of each period's array operations is shared by more flights (`bench_batch.py
#: --campaign-group`: 3.1 us of CPU per flight-period for 1,500 flights, 2.1 us for
#: 3,000, 1.3 us for 6,000, on one machine), so fewer and larger batches fly faster.
BATCHES_PER_WORKER_GROUPED = 2
MAX_BATCH_GROUPED = 2500
#: Rough paces (flight seconds per wall second, one core) of a flight flown alone and of
#: a flight among thousands flown at once (engine.run_batch, paper profile).
ASSUMED_RTF = 4.0
ASSUMED_RTF_BATCHED = 1000.0


def check_variants(spec: CampaignSpec) -> dict[str, str]:
    """The variants whose controller overrides ``controller.yaml`` does not take, and why
    (a variant marked ``required`` raises instead)."""
    skipped = {}
    for variant in spec.variants:
        if not variant.controller:
            continue
        try:
            default_engine.variant_controller(variant.controller)
        except ConfigError as err:
            if variant.required:
                raise ConfigError(spec.path, f"variants.{variant.name}", str(err)) from None
            skipped[variant.name] = str(err)
    return skipped


def default_batch_size(spec: CampaignSpec, todo: int, workers: int) -> int:
    grouped = default_engine.flown_at_once(spec)
    pace = ASSUMED_RTF_BATCHED if grouped else ASSUMED_RTF
    # a flight and its share of the twin its failure cases share
    twin_share = 1.0 / max(spec.n_failure_cases, 1) if spec.twin else 0.0
    per_flight = spec.duration_s * (1.0 + twin_share) / pace + 0.2 / pace
    by_time = max(1, int(BATCH_TARGET_S / per_flight))
    per_worker = BATCHES_PER_WORKER_GROUPED if grouped else BATCHES_PER_WORKER
    by_balance = max(1, math.ceil(todo / (max(workers, 1) * per_worker)))
    return max(1, min(by_time, by_balance, MAX_BATCH_GROUPED if grouped else MAX_BATCH))


@dataclass
class RunSummary:
    planned: int
    flyable: int
    already: int
    flown: int = 0
    duplicates: int = 0
    lost: int = 0
    errors: int = 0
    failed_batches: list = field(default_factory=list)
    skipped_variants: dict = field(default_factory=dict)
    executor: str = ""
    batch_size: int = 0
    run: int = 0

    @property
    def complete(self) -> bool:
        return self.already + self.flown == self.flyable


def make_executor(workers: int | None, scheduler: str | None, stream=sys.stderr):
    if scheduler:
        if not dask_available():
            raise ConfigError("--scheduler", "", "needs Dask's distributed: pip install "
                              "'octo-smc-sitl[campaign]'")
        return DaskExecutor(scheduler=scheduler)
    if workers == 0:
        return InProcessExecutor()
    if not dask_available():
        print("octo-campaign: Dask's distributed is not installed (pip install "
              "'octo-smc-sitl[campaign]'): flying in this process, one flight at a time",
              file=stream, flush=True)
        return InProcessExecutor()
    return DaskExecutor(workers=workers)


def run_campaign(spec: CampaignSpec, out_dir, *, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False,
                 batch_size: int | None = None, run_batch=None, command: str = "",
                 stream=sys.stderr, progress_interval_s: float = 5.0,
                 progress_bar: bool | None = None, executor=None) -> RunSummary:
    """Fly what the store of ``out_dir`` does not have yet and return what happened.
    ``executor``: one already entered (its caller closes it), else one made from
    ``workers`` and ``scheduler``."""
    run_batch = run_batch or default_engine.run_batch
    skipped = check_variants(spec)
    if len(skipped) == len(spec.variants):
        name, reason = next(iter(skipped.items()))
        raise ConfigError(spec.path, f"variants.{name}", f"no variant can fly: {reason}")
    store = CampaignStore.open_for_run(out_dir, spec.path.read_text(encoding="utf-8"),
                                       spec.digest, spec.n_flights, resume)
    try:
        jobs = [job for job in plan(spec) if job.variant not in skipped]
        store.set_meta(name=spec.name, description=spec.description,
                       spec_path=str(spec.path), skipped_variants=skipped,
                       variants=[v.name for v in spec.variants], n_flyable=len(jobs))
        for name, reason in skipped.items():
            print(f"octo-campaign: variant {name} skipped: {reason}", file=stream, flush=True)
        done = store.done()
        # flights that share a fault-free twin (one profile, replicate and variant) go
        # out together, so that a batch flies their twin once
        todo = sorted((job for job in jobs if job.index not in done),
                      key=lambda j: (j.profile, j.replicate, j.variant, j.index))
        summary = RunSummary(planned=spec.n_flights, flyable=len(jobs),
                             already=len(jobs) - len(todo), skipped_variants=skipped)
        with (contextlib.nullcontext(executor) if executor is not None
              else make_executor(workers, scheduler, stream)) as executor:
            size = batch_size or spec.batch_size or default_batch_size(
                spec, len(todo), executor.workers)
            batches = [todo[i:i + size] for i in range(0, len(todo), size)]
            summary.executor, summary.batch_size = executor.description, size
            summary.run = store.start_run(command, executor.description)
            print(f"octo-campaign: {spec.name}: {len(jobs)} flights, {summary.already} "
                  f"already stored, flying {len(todo)} in {len(batches)} batches of up to "
                  f"{size} ({executor.description})", file=stream, flush=True)
            progress = Progress(len(jobs), summary.already, stream, progress_interval_s,
                                progress_bar)
            try:
                for batch, rows, error in executor.run(batches, run_batch,
                                                       f"octo-campaign-{spec.digest[:16]}"):
                    if error is not None:
                        ids = [job.index for job in batch]
                        summary.failed_batches.append((ids, f"{type(error).__name__}: {error}"))
                        shown = ", ".join(str(i) for i in ids[:8]) + (", ..." if len(ids) > 8
                                                                      else "")
                        print(f"octo-campaign: a batch failed ({type(error).__name__}: "
                              f"{error}); its flights ({shown}) are left for --resume",
                              file=stream, flush=True)
                        continue
                    new = store.write(rows)
                    summary.flown += new
                    summary.duplicates += len(rows) - new
                    summary.lost += sum(1 for r in rows if r.get("status") == "ok"
                                        and r.get("lost"))
                    summary.errors += sum(1 for r in rows if r.get("status") != "ok")
                    progress.update(rows)
            finally:
                progress.close()
        store.finish_run()
        return summary
    finally:
        store.close()
