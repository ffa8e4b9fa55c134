"""Sweeps: many training runs, on local processes or as Ray tasks, idempotent and resumable.

A sweep is a list of :class:`Job` (env, agent, seed, config). Each job owns the run directory
``out/<env>/<agent>/seed-<seed>``; a prune job (:func:`plan_prune_jobs`) continues a finished
run of a polynomial agent in ``out/<env>/<agent>+prune<K>/seed-<seed>``. Running a job trains
it from scratch, resumes it from its checkpoint, or does nothing if it is finished, so rerunning
a sweep skips finished runs and resumes interrupted ones. A failing job is reported with its
error and does not stop the others.

Backends run the same function :func:`run_job`: ``"local"`` in a pool of processes with one
torch thread each, ``"ray"`` as Ray tasks (``ray.init(address=...)`` for a cluster, a local Ray
instance by default; ``pip install sparsepolicy[ray]``).

A job's run directory is locked by the process that trains it (``runs.run_lock``): a second
sweep over the same directory reports such jobs as "busy" and leaves them alone, and repeated
agents or seeds in one plan are merged. SIGTERM (what a batch scheduler sends) and SIGINT stop
the sweep *and its workers* (processes terminated, Ray tasks cancelled); every run stays
resumable from its last checkpoint, so rerunning the sweep continues it.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sparsepolicy.envs import ensure_registered, pde_entry, require_valid_definition
from sparsepolicy.envs.task_vector import ENV_WORKERS_VARIABLE
from sparsepolicy.experiments import provenance
from sparsepolicy.experiments.config import (
    AGENTS,
    TrainConfig,
    agent_spec,
    preset,
    read_run_config,
    run_label,
)
from sparsepolicy.experiments.runs import RunDirectoryBusy, load_checkpoint

__all__ = [
    "BACKENDS",
    "Job",
    "JobResult",
    "SweepStopped",
    "job_state",
    "plan_jobs",
    "plan_prune_jobs",
    "run_job",
    "run_sweep",
]

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Job:
    """One training run of a sweep; with ``source``, the run continues that finished run
    (``train(..., source=)``: pruning and fine-tuning)."""

    config: TrainConfig
    run_dir: str
    source: str | None = None
    pde: dict[str, Any] | None = None
    """``PDEEntry.registration()`` of the job's PDE, for workers that do not have it."""

    @property
    def name(self) -> str:
        return f"{self.config.env}/{run_label(self.config)}/seed-{self.config.seed}"


@dataclass(frozen=True)
class JobResult:
    """What became of a job: ``status`` is "trained", "resumed", "skipped" (finished before),
    "busy" (another process owns its directory) or "failed"; ``error`` holds the failure, or
    a note (a skipped run trained by other code than this)."""

    name: str
    run_dir: str
    status: str
    wall_time: float
    error: str = ""


def plan_jobs(
    env: str,
    agents: Sequence[str],
    seeds: Sequence[int],
    preset_name: str,
    out: str | Path,
    overrides: dict[str, Any] | None = None,
) -> list[Job]:
    """The jobs of a sweep: every agent with every seed, in ``out/<env>/<agent>/seed-<seed>``;
    an agent given as ``agent@preset`` trains under that preset (``config.agent_spec``).

    Raises:
        ValueError: No agent or seed, or an agent named twice (under two presets: one run
            directory).
    """
    if not agents or not seeds:
        raise ValueError("a sweep needs at least one agent and one seed")
    require_valid_definition(pde_entry(env).pde)  # refused before any job starts
    specs = [agent_spec(spec) for spec in dict.fromkeys(agents)]
    names = [agent for agent, _ in specs]
    twice = sorted({a for a in names if names.count(a) > 1})
    if twice:
        raise ValueError(f"agents: {twice} named under two presets; one run per agent and seed")
    jobs = []
    # one job per run directory: a repeated agent or seed would train the same run twice
    for agent, own_preset in specs:
        for seed in dict.fromkeys(seeds):
            config = preset(
                own_preset or preset_name, env, agent=agent, seed=seed, **(overrides or {})
            )
            run_dir = str(Path(out) / env / agent / f"seed-{seed}")
            jobs.append(Job(config, run_dir, pde=config.pde_entry.registration()))
    return jobs


def plan_prune_jobs(
    jobs: Sequence[Job], terms: int, out: str | Path, per: str = "actuator"
) -> list[Job]:
    """For every job of a polynomial agent, a job that prunes its finished run to ``terms``
    and fine-tunes it for a quarter of its episodes (``default_fine_tuning_episodes``), in
    ``out/<env>/<agent>+prune<K>/seed-<seed>``."""
    from sparsepolicy.experiments.train import default_fine_tuning_episodes, pruned_config

    pruned = []
    for job in jobs:
        if not AGENTS[job.config.agent].has_law or job.config.prune.terms:
            continue
        episodes = default_fine_tuning_episodes(job.config)
        config = pruned_config(job.config, terms, episodes, per)
        run_dir = Path(out) / config.env / run_label(config) / f"seed-{config.seed}"
        pruned.append(Job(config, str(run_dir), source=job.run_dir, pde=job.pde))
    return pruned


def job_state(job: Job) -> str:
    """``"new"``, ``"partial"`` (has a checkpoint, not finished) or ``"done"``."""
    run_dir = Path(job.run_dir)
    checkpoint = run_dir / "checkpoint.pt"
    if not checkpoint.exists():
        return "new"
    try:
        rounds = int(load_checkpoint(checkpoint)["round"])
    except ValueError:
        return "partial"
    return "done" if rounds >= job.config.rounds else "partial"


def run_job(job: Job) -> JobResult:
    """Train, resume or skip one job; never raises (a failure is a result)."""
    from sparsepolicy._memory import keep_freed_memory
    from sparsepolicy._threads import set_threads
    from sparsepolicy.experiments.train import train

    set_threads(1)
    keep_freed_memory()  # a worker is a process of its own (local or Ray)
    start = time.perf_counter()
    try:
        if job.pde is not None:  # a PDE its parent registered at run time
            ensure_registered(job.config.env, job.pde)
        state = job_state(job)
        if state == "done":
            _check_config(job)
            changed = provenance.code_changes(job.run_dir)
            note = f"note: trained by other code ({changed})" if changed else ""
            return JobResult(job.name, job.run_dir, "skipped", 0.0, note)
        train(job.config, job.run_dir, resume=state == "partial", source=job.source)
        status = "resumed" if state == "partial" else "trained"
        return JobResult(job.name, job.run_dir, status, time.perf_counter() - start)
    except RunDirectoryBusy as err:  # another sweep (or train) owns it: leave it to them
        return JobResult(job.name, job.run_dir, "busy", time.perf_counter() - start, str(err))
    except Exception as err:  # a failed job is reported, the sweep goes on
        message = f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=3)}"
        return JobResult(job.name, job.run_dir, "failed", time.perf_counter() - start, message)


def _check_config(job: Job) -> None:
    if read_run_config(job.run_dir) != job.config:
        raise ValueError(f"{job.run_dir} holds a finished run with a different config")


def run_sweep(
    jobs: Sequence[Job],
    backend: str = "local",
    workers: int = 2,
    address: str | None = None,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run every job on ``backend``; results come back in job order.

    Args:
        jobs: The jobs.
        backend: ``"local"`` (processes) or ``"ray"``.
        workers: Parallel jobs (local backend); Ray schedules one CPU per job.
        address: Ray cluster address (``None``: a local Ray instance).
        on_result: Called as each job finishes (progress display).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}; got {backend!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1; got {workers}")
    runner = _run_local if backend == "local" else _run_ray
    results = runner(list(jobs), workers, address, on_result or (lambda result: None))
    return sorted(results, key=lambda r: [j.run_dir for j in jobs].index(r.run_dir))


class SweepStopped(Exception):
    """The sweep was stopped by a signal (SIGTERM or SIGINT); its workers are stopped too.

    Attributes:
        signum: The signal's number.
    """

    def __init__(self, signum: int):
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


@contextlib.contextmanager
def _stopped_by_signals(raise_in_handler: bool = True):
    """Inside the block, SIGTERM and SIGINT stop the sweep (a no-op outside the main thread:
    Python delivers signals to the main thread only).

    Yields:
        A list that receives the signal's number. With ``raise_in_handler`` the handler raises
        :class:`SweepStopped` at once (fine in pure-Python waits); without, the caller polls the
        list (a raise inside a compiled call such as ``ray.wait`` would be mangled).
    """
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def stop(signum, frame):
        received.append(signum)
        if raise_in_handler:
            raise SweepStopped(signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield received
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_local(jobs, workers, address, on_result) -> list[JobResult]:
    if address is not None:
        raise ValueError("--address is for the ray backend")
    results = []
    context = multiprocessing.get_context("spawn")  # fresh interpreters: no forked threads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    try:
        with _stopped_by_signals():
            _collect_local(pool, jobs, on_result, results)
    except BaseException:
        # Stop the workers with the sweep (the executor has no public call for it before
        # Python 3.14): SIGTERM ends a training process at once; its run resumes from its
        # last checkpoint.
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return results


def _collect_local(pool, jobs, on_result, results) -> None:
    futures = {pool.submit(run_job, job): job for job in jobs}
    for future in as_completed(futures):
        job = futures[future]
        try:
            result = future.result()
        except Exception as err:  # the worker process died (killed, out of memory, ...)
            result = JobResult(
                job.name,
                job.run_dir,
                "failed",
                0.0,
                f"worker process died: {type(err).__name__}: {err}",
            )
        on_result(result)
        results.append(result)


def _run_ray(jobs, workers, address, on_result) -> list[JobResult]:
    try:
        import ray
    except ImportError as err:
        raise ValueError("the ray backend needs Ray: pip install 'sparsepolicy[ray]'") from err
    started_here = not ray.is_initialized()
    if started_here:
        kwargs = {"address": address} if address else {"num_cpus": workers}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
    pending: dict = {}
    try:
        # a cluster's workers do not inherit this process's environment: hand on --env-workers
        workers_env = os.environ.get(ENV_WORKERS_VARIABLE)
        runtime_env = {"env_vars": {ENV_WORKERS_VARIABLE: workers_env}} if workers_env else None
        task = ray.remote(num_cpus=1, runtime_env=runtime_env)(run_job)
        results = []
        with _stopped_by_signals(raise_in_handler=False) as received:
            pending = {task.remote(job): job for job in jobs}
            while pending:
                if received:
                    raise SweepStopped(received[0])
                # poll, so that a signal is acted on within a second
                done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in done:
                    pending.pop(ref)
                    result = ray.get(ref)
                    on_result(result)
                    results.append(result)
        return results
    except BaseException:
        for ref in pending:  # stop the tasks with the sweep
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
