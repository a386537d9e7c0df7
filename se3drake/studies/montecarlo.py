"""Almost-global stability by Monte Carlo: ``se3drake montecarlo``.

    se3drake montecarlo SCENARIO.yaml --samples N [--seed S] [--workers W] [--out DIR]
        [--duration T] [--position-range P] [--velocity-range V] [--rate-range W]
        [--compare-unwinding] [--progress]
    python -m se3drake.reports.montecarlo_report --report      # regenerates analysis/montecarlo.md

Theorems 4.3.1 and 4.3.4 claim almost-global asymptotic stability of hover:
from every initial state outside a set of measure zero the loop converges.  A
Monte Carlo run tests that claim on the scenario's closed loop:

Sampling
    Initial attitudes are uniform on SO(3) (Haar measure): a unit quaternion is a
    normalised 4-D standard Gaussian, which is uniform on S^3, and sigma(Q) is then
    uniform on SO(3).  A quaternion plant starts at the drawn quaternion *with its
    sign* (Q and -Q are the same rotation but not the same state of the quaternion
    loop: see the unwinding section).  Positions are uniform in the box
    ``xbar +- P`` (default 2 m per axis), velocities in ``+- V`` (1 m/s), body
    rates in ``+- W`` (1 rad/s).  The samples are drawn in the parent from
    ``numpy.random.default_rng(seed)``, one sample after the other (quaternion,
    position, velocity, rate), so sample k is the same whatever the number of
    workers or of samples.  They are drawn lazily, ``SAMPLE_CHUNK`` (1000,
    :mod:`se3drake.core.limits`) at a time, as the pool needs them
    (:func:`iter_initial_conditions`): the stream is the one of
    :func:`draw_initial_conditions`, which draws them all at once, but a study of a
    million samples never holds a million initial states.

A scenario with a reference (``reference:``, a tracking file)
    The study then tests the tracking loop: positions are drawn around x_d(0) (xbar
    stands for it above), and a sample's errors are the tracking errors of
    ``se3drake simulate``, |x - x_d(t)| (and, at the end, the attitude error to the
    extraction's R_d(T)), never the distance to a ``target_position`` the loop does not
    use.  ``montecarlo.json`` says what the errors are measured against
    (``measured_against``).  The unwinding comparison starts at a hover point, so it
    needs a regulation scenario.

Classification and the runs (:mod:`se3drake.studies.montecarlo_runner`)
    Each sample runs on a :class:`~se3drake.studies.montecarlo_runner.SampleRunner`: the
    scenario's diagram built once per process and reset for every sample; a sample
    has *converged* if it never raised and ends within ``POSITION_TOL`` of xbar and
    ``ATTITUDE_TOL`` of the hover attitude.  Samples are sent in chunks
    (:func:`simulate_chunk`) to a ``concurrent.futures.ProcessPoolExecutor``
    (``workers=1`` runs in-process, serially), a few tasks per worker in flight at a
    time; :func:`memory_comparison` measures what rebuilding the diagram for every
    sample would cost instead.

Budgets, divergence and Ctrl-C
    Every sample runs under the wall-clock budget ``max_wall_time`` (default the
    scenario's ``simulation.max_wall_time``) and the divergence check of
    ``se3drake simulate``: a sample past either is a result (``status``
    ``stopped`` or ``diverged``, not converged, with its ``reason``), not a hang.
    The worker processes ignore SIGINT, so Ctrl-C (to the parent or to the whole
    process group) reaches the parent only; with ``partial=True`` it cancels the
    pending tasks, stops the pool without waiting for the queued work (the busy
    workers are terminated) and returns the finished samples with
    ``"status": "interrupted"`` (without ``partial`` it re-raises the
    KeyboardInterrupt once the pool is stopped).  A study that ran every sample
    says ``"status": "completed"``.

Running on a cluster (Dask)
    :func:`run_montecarlo` takes any ``concurrent.futures.Executor`` as
    ``executor``; the work unit is the module-level function
    :func:`simulate_chunk` with plain picklable arguments (the scenario as YAML
    text, the duration, a list of initial-condition dicts), and the per-process
    diagram cache works in any long-lived worker process.  With Dask
    (``distributed``, not a dependency of se3drake, and not installed here)::

        from distributed import Client
        from se3drake.studies.montecarlo import run_montecarlo
        from se3drake.reports.montecarlo_report import write_report
        from se3drake.scenarios.tracking import load_scenario
        client = Client("scheduler-address:8786")        # workers need se3drake installed
        sc = load_scenario("diagrams/thesis/fig5_2_rotation_upside_down.yaml")
        res = run_montecarlo(sc, samples=10000, seed=1, executor=client.get_executor(),
                             workers=64)                # workers: only sets the chunking
        write_report(res, "out/mc", sc)

    ``client.get_executor()`` returns a ``concurrent.futures.Executor`` whose
    futures work with ``concurrent.futures.as_completed``; the results do not
    depend on the executor (the samples are drawn in the caller).  The cache is per
    thread, so an executor that runs tasks in threads (a Dask worker with several
    threads, a ``ThreadPoolExecutor``) gives each thread its own diagram; Python
    LeafSystems hold the GIL, so use processes (``dask worker --nthreads 1
    --nworkers N``) for speed.

Other studies on the same machinery (:class:`SampleSetup`)
    ``run_montecarlo(..., setup=S)`` runs another study through the same executor,
    lazy chunked submission, Ctrl-C handling, budgets, per-worker runners and replay
    files: ``S.draw`` yields the samples (dicts with at least the keys of an initial
    state; by default the random initial states above), ``S.scenario(base, sample)``
    is the sample's scenario (evaluated in the worker; samples whose scenarios are
    equal share one cached runner there), and ``S.record(record, sample)`` turns the
    runner's record (with its trajectory when ``S.keep_trajectory``) into the study's
    (its ``converged`` decides what is a failure).  A failure's replay file is
    ``S.scenario(base, sample)`` at the sample's initial state.  ``setup`` is sent
    to the workers with each task, so it must be picklable.
    :mod:`se3drake.studies.robustness` is such a study (plant and wind parameters per sample).

Unwinding (:func:`unwinding_comparison`)
    S^3 covers SO(3) twice, and continuous feedback on S^3 that stabilises
    ``Q = I`` must unwind (Bhat and Bernstein 2000): started at the hover
    attitude but with the opposite quaternion (error ``eta`` near -1), Wen's
    ``QuaternionPD`` (``sign: wen``) rotates the vehicle by almost ``2 pi`` before
    settling, and the thrust sweeping around moves it away from its hover point;
    the discontinuous ``sign: short_way`` law rotates by about the physical
    attitude error.  The comparison measures the angle travelled and the position
    excursion of both.

Reports (:mod:`se3drake.reports.montecarlo_report`)
    This module computes and returns dicts; ``montecarlo.json``, ``montecarlo.md``,
    the plots, the replay files and ``analysis/montecarlo.md`` are written by
    :mod:`se3drake.reports.montecarlo_report` (its names stay importable from here).
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Dict, Iterable, Iterator, List, Optional

from tqdm import tqdm

from se3drake.blocks.control.attitude_stabilizer import QuaternionPD
from se3drake.core.limits import limit
from se3drake.run.batch import check_stepper
from se3drake.run.simulate import check_backend
from se3drake.scenarios.tracking import Scenario, dump_scenario, load_scenario, validate
from se3drake.studies.montecarlo_runner import (
    ATTITUDE_TOL,
    MAX_STEPS,
    POSITION_TOL,
    SampleRunner,
    rss_mb,
)
from se3drake.studies.montecarlo_sampling import (
    DEFAULT_POSITION_RANGE,
    DEFAULT_RATE_RANGE,
    DEFAULT_VELOCITY_RANGE,
    SampleSetup,
    _dist,
    measured_against,
)
from se3drake.studies.workers import ignore_sigint as _ignore_sigint
from se3drake.studies.workers import stop_pool as _stop_pool


# --------------------------------------------------------------------------
# The work unit: one diagram per process, a chunk of samples
# --------------------------------------------------------------------------
#: This process's runners, keyed by (thread, scenario YAML, duration, max_steps): one
#: diagram per worker thread (a Simulator must not be shared by two threads; Dask
#: workers run tasks in threads).
_RUNNERS: Dict[tuple, SampleRunner] = {}


#: the sub-folder of a run's replay files (``failures/sample_00003.yaml``; Monte Carlo
#: and robustness both write there): what their output folders claim before the run.
REPLAYS = "failures/"


#: the last runner of each (thread, stepper) of :func:`simulate_chunk`: it takes the next
#: sample that differs only in run-time parameters (:meth:`SampleRunner.retarget`).
_LAST: Dict[tuple, SampleRunner] = {}


def keep_runner(runner: SampleRunner, stepper: Optional[str] = None):
    """Make ``runner`` this thread's last runner of ``stepper``: :func:`simulate_chunk`'s
    next sample that differs from it only in run-time values retargets it instead of
    building a loop, here and in the workers a local pool forks from this process
    (:func:`se3drake.studies.robustness.run_robustness` builds one runner before its
    pool starts)."""
    _LAST[(threading.get_ident(), check_stepper(stepper))] = runner


#: Diagrams built by this process (for the memory test and the report).
_BUILDS = 0


_MAX_CACHED = 8


def _runner(scenario_yaml: str, duration: float, max_steps: int,
            stepper: Optional[str] = None):
    global _BUILDS
    key = (threading.get_ident(), scenario_yaml, float(duration), int(max_steps), stepper)
    r = _RUNNERS.get(key)
    if r is not None:
        return r, False
    if len(_RUNNERS) >= _MAX_CACHED:
        _RUNNERS.pop(next(iter(_RUNNERS)))
    r = SampleRunner(load_scenario(data=scenario_yaml), duration, max_steps,
                     stepper=stepper)
    _RUNNERS[key] = r
    _BUILDS += 1
    return r, True


#: base scenarios of the setup tasks, by YAML text (parsed once per process).
_BASES: Dict[str, Scenario] = {}


def _base(scenario_yaml: str) -> Scenario:
    sc = _BASES.get(scenario_yaml)
    if sc is None:
        if len(_BASES) >= _MAX_CACHED:
            _BASES.pop(next(iter(_BASES)))
        sc = _BASES[scenario_yaml] = load_scenario(data=scenario_yaml)
    return sc


def simulate_chunk(scenario_yaml: str, duration: float, ics: List[Dict[str, Any]],
                   max_steps: int = MAX_STEPS,
                   max_wall_time: Optional[float] = None,
                   setup: Optional[SampleSetup] = None,
                   stepper: Optional[str] = None) -> Dict[str, Any]:
    """Run a chunk of samples in this process: the unit of work sent to an executor.

    Builds the scenario's diagram on this process's first call (then reuses it) and
    returns ``{"pid", "host", "built", "rss": [(time, MB), ...], "results": [...]}``,
    with the RSS read before the first sample and after each one.  ``max_wall_time``
    is each sample's wall-clock budget (s; default the scenario's).  With ``setup``
    (a :class:`SampleSetup`) each sample runs ``setup.scenario(base, sample)``, on
    this process's cached runner of that scenario, and its record is
    ``setup.record(...)``; ``built`` counts the diagrams built for the chunk.
    ``stepper``: ``compiled`` (default) or ``drake`` (:mod:`se3drake.run.batch`); the
    result's ``stepper`` says which ran, ``stepper_note`` why not the compiled one.
    """
    before = rss_mb()
    if setup is None:
        runner, built = _runner(scenario_yaml, duration, max_steps, stepper)
    else:
        base, built = _base(scenario_yaml), 0
    rss = [(time.time(), rss_mb())]
    results = []
    for ic in ics:
        if setup is None:
            rec = runner.simulate(ic, max_wall_time=max_wall_time)
        else:
            t0 = time.perf_counter()
            sc = setup.scenario(base, ic)
            # the last runner of this setup takes the sample when only run-time
            # parameters differ (one loop, no build); else the sample's own runner
            slot = (threading.get_ident(), stepper)
            last = _LAST.get(slot)
            if last is not None and last.duration == float(duration) and \
                    last.max_steps == int(max_steps) and last.retarget(sc):
                runner, new = last, False
            else:
                runner, new = _runner(dump_scenario(sc), duration, max_steps, stepper)
                if runner.retargeted and not runner.retarget(sc):  # (its own values back)
                    raise AssertionError("a runner does not take its own scenario back")
                _LAST[slot] = runner
            build_s = time.perf_counter() - t0
            built += int(new)
            rec = setup.record(runner.simulate(ic, keep_trajectory=setup.keep_trajectory,
                                               max_wall_time=max_wall_time), ic)
            rec["build_s"] = build_s           # the sample's scenario built (0 if cached)
        rec["rss_mb"] = rss_mb()
        rss.append((time.time(), rec["rss_mb"]))
        results.append(rec)
    ran = runner if ics else None
    return {"pid": os.getpid(), "host": socket.gethostname(), "built": built,
            "stepper": getattr(ran, "stepper", None),
            "stepper_note": getattr(ran, "stepper_note", None),
            "rss_mb_before_build": before if built else None, "rss": rss,
            "results": results}


# --------------------------------------------------------------------------
# The driver
# --------------------------------------------------------------------------
def _chunks(items, size):
    return [items[i:i + size] for i in range(0, len(items), size)]


def _tasks(blocks: Iterable[List[Dict[str, Any]]], size: int) -> Iterator[List[Dict[str, Any]]]:
    """The samples of ``blocks`` regrouped in tasks of ``size`` (the last may be
    shorter), drawing a block only when the tasks before it are out."""
    buf: List[Dict[str, Any]] = []
    for block in blocks:
        for ic in block:
            buf.append(ic)
            if len(buf) == size:
                yield buf
                buf = []
    if buf:
        yield buf


def _tracker_label(sc: Scenario):
    tk = sc.tracker
    extra = f", sign={tk.sign}" if isinstance(tk, QuaternionPD) else f", form={tk.form}"
    return f"{type(tk).__name__}({extra[2:]})"


def run_montecarlo(scenario: Scenario, samples: int, seed: int = 0, *, executor=None,
                   workers: Optional[int] = None, duration: Optional[float] = None,
                   position_range=DEFAULT_POSITION_RANGE, velocity_range=DEFAULT_VELOCITY_RANGE,
                   rate_range=DEFAULT_RATE_RANGE, chunksize: Optional[int] = None,
                   progress: Optional[bool] = None, stream=None,
                   max_steps: int = MAX_STEPS, mp_context=None,
                   scenario_file: Optional[str] = None,
                   initial_conditions: Optional[List[Dict[str, Any]]] = None,
                   backend: Optional[str] = None, max_wall_time: Optional[float] = None,
                   partial: bool = False, sample_chunk: Optional[int] = None,
                   setup: Optional[SampleSetup] = None,
                   max_tasks_per_child: Optional[int] = None,
                   stepper: Optional[str] = None,
                   ) -> Dict[str, Any]:
    """Monte Carlo test of a scenario's almost-global stability (see the module doc).

    Args:
        scenario: the closed loop (its ``initial`` is ignored).
        samples: number of initial states.
        seed: seed of ``numpy.random.default_rng`` (the samples are drawn here).
        executor: any ``concurrent.futures.Executor`` (e.g. Dask's
            ``Client.get_executor()``); None: a ProcessPoolExecutor of ``workers``
            processes (which ignore SIGINT), or in-process serial runs when
            ``workers == 1``.
        workers: processes (default: the CPU count); with ``executor``, only the chunking.
        duration: simulated time per sample (default: the scenario's).
        position_range, velocity_range, rate_range: half-widths P, V, W of the boxes.
        chunksize: samples per task (default: about four tasks per worker, at most
            ``sample_chunk``).
        progress: True always shows a progress bar (tqdm) on ``stream``; None when
            the run takes more than ~2 s; False never.
        initial_conditions: use these dicts instead of drawing (``index`` keys kept).
        backend: ``compiled`` or ``diagram`` (default: the scenario's
            ``simulation.backend``); every worker builds, or loads from the cache, its
            own compiled loop once (a Dask worker on another machine too).
        max_wall_time: wall-clock budget of each sample (s; default the scenario's
            ``simulation.max_wall_time``); a sample past it stops, not converged.
        partial: on Ctrl-C (KeyboardInterrupt) stop the pool and return the finished
            samples with ``"status": "interrupted"``; without it the pool is stopped
            and the KeyboardInterrupt re-raised.
        sample_chunk: samples drawn at a time (default ``limit("SAMPLE_CHUNK")``).
        setup: a :class:`SampleSetup`: what the study draws, runs and records per
            sample (module doc); None: the Monte Carlo of initial states.
        max_tasks_per_child: replace a worker of the pool created here after this many
            tasks (``ProcessPoolExecutor``'s option, which starts the workers with
            ``spawn``): bounds the memory of studies that build a diagram per sample.
        stepper: ``compiled`` (default: the compiled integrator, Drake's steps and states
            bit for bit, :mod:`se3drake.run.batch`) or ``drake`` (Drake's Simulator); a
            loop the compiled integrator does not take runs on Drake's, and the result's
            ``stepper_note`` says why.
    Returns:
        The dict written to ``montecarlo.json`` (see
        :func:`se3drake.reports.montecarlo_report.write_report`).
    """
    stream = sys.stderr if stream is None else stream   # resolved per call
    stepper = check_stepper(stepper)
    if backend is not None:
        scenario = dataclasses.replace(scenario, simulation=dataclasses.replace(
            scenario.simulation, backend=check_backend(backend)))
    validate(scenario)
    T = float(scenario.simulation.duration if duration is None else duration)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"duration must be a finite number > 0, got {T}")
    if initial_conditions is None:
        if int(samples) < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        requested = int(samples)
    else:
        initial_conditions = list(initial_conditions)
        requested = len(initial_conditions)
    workers = int(workers) if workers else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    budget = scenario.simulation.max_wall_time if max_wall_time is None else max_wall_time
    budget = math.inf if budget is None else float(budget)
    if not budget > 0:
        raise ValueError(f"max_wall_time must be > 0 (s), got {budget}")
    sample_chunk = int(limit("SAMPLE_CHUNK") if sample_chunk is None else sample_chunk)
    if sample_chunk < 1:
        raise ValueError(f"sample_chunk must be >= 1, got {sample_chunk}")
    drawer = setup if setup is not None else SampleSetup()
    blocks = (drawer.draw(scenario, requested, seed, sample_chunk, position_range,
                          velocity_range, rate_range)
              if initial_conditions is None else iter([initial_conditions]))
    text = dump_scenario(scenario)
    serial = executor is None and workers == 1
    if chunksize is None:
        chunksize = 1 if serial else max(1, min(math.ceil(requested / (4 * workers)),
                                                sample_chunk))
    tasks = _tasks(blocks, int(chunksize))
    # progress: True always, None once the run has taken 2 s, False never (on ``stream``;
    # a log file, not a terminal, gets an update every 10 s unless progress is asked for).
    tty = bool(getattr(stream, "isatty", lambda: False)())
    bar = tqdm(total=requested, desc="montecarlo", unit="sample", file=stream,
               disable=not progress and progress is not None,
               delay=0.0 if progress else 2.0,
               mininterval=0.25 if (tty or progress) else 10.0, dynamic_ncols=True)
    outputs: List[Dict[str, Any]] = []
    kept: Dict[int, Dict[str, Any]] = {}         # the initial states of the failures
    conv = 0
    interrupted = False
    builds0 = _BUILDS
    wall0 = time.perf_counter()

    def take(out, ics):
        nonlocal conv
        by_index = {ic["index"]: ic for ic in ics}
        for r in out["results"]:
            if not r["converged"]:
                kept[r["index"]] = by_index[r["index"]]
        outputs.append(out)                       # last: a finished task counts whole
        conv += sum(r["converged"] for r in out["results"])
        bar.set_postfix_str(f"{conv} converged", refresh=False)
        bar.update(len(out["results"]))

    try:
        try:
            if serial:
                for ch in tasks:
                    take(simulate_chunk(text, T, ch, max_steps, budget, setup, stepper), ch)
            else:
                own = executor is None
                extra = ({} if max_tasks_per_child is None
                         else {"max_tasks_per_child": int(max_tasks_per_child)})
                ex = executor if not own else ProcessPoolExecutor(
                    max_workers=workers, mp_context=mp_context, initializer=_ignore_sigint,
                    **extra)
                # A few tasks per worker in flight: the rest are drawn as these finish.
                in_flight = 2 * workers
                pending: Dict[Any, List[Dict[str, Any]]] = {}

                def fill():
                    while len(pending) < in_flight:
                        ch = next(tasks, None)
                        if ch is None:
                            return
                        pending[ex.submit(simulate_chunk, text, T, ch, max_steps,
                                          budget, setup, stepper)] = ch
                try:
                    fill()
                    while pending:
                        done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                        for f in done:
                            take(f.result(), pending.pop(f))
                        fill()
                except BaseException:
                    # Ctrl-C (or a broken pool): do not wait for the queued work.
                    for f in pending:
                        f.cancel()
                    if own:
                        own = False
                        _stop_pool(ex)
                    raise
                finally:
                    if own:
                        ex.shutdown()
        except KeyboardInterrupt:
            if not partial:
                raise
            interrupted = True
    finally:
        bar.close()
    wall = time.perf_counter() - wall0

    results = sorted((r for out in outputs for r in out["results"]), key=lambda r: r["index"])
    workers_seen: Dict[str, Dict[str, Any]] = {}
    for out in outputs:
        key = f"{out['host']}:{out['pid']}"
        w = workers_seen.setdefault(key, {"rss": [], "samples": 0, "built": 0,
                                          "rss_mb_before_build": None})
        w["rss"].extend(out["rss"])
        w["samples"] += len(out["results"])
        w["built"] += int(out["built"])
        if out["rss_mb_before_build"] is not None:
            w["rss_mb_before_build"] = out["rss_mb_before_build"]
    rss_by_worker = {}
    for key, w in workers_seen.items():
        trace = [mb for _, mb in sorted(w["rss"])]
        rss_by_worker[key] = {"samples": w["samples"], "diagrams_built": w["built"],
                              "rss_mb_before_build": w["rss_mb_before_build"],
                              "rss_mb_first": trace[0], "rss_mb_last": trace[-1],
                              "rss_mb_max": max(trace),
                              "rss_mb_growth": trace[-1] - trace[0],
                              "rss_mb_trace": trace}

    def largest(key):
        vals = [w[key] for w in rss_by_worker.values()]
        return max(vals) if vals else None

    failures = []
    for r in results:
        if r["converged"]:
            continue
        ic = kept[r["index"]]
        failures.append({
            "index": r["index"], "status": r.get("status"), "reason": r["reason"],
            "error": r["error"],
            "position": ic["position"], "velocity": ic["velocity"],
            "attitude": ic["attitude"], "quaternion": ic["quaternion"],
            "angular_velocity": ic["angular_velocity"],
            "final_position_error_m": r["final_position_error_m"],
            "final_attitude_error_rad": r["final_attitude_error_rad"],
            "replay": f"{REPLAYS}sample_{r['index']:05d}.yaml",
            **{k: ic[k] for k in ("actuator_state", "parameters") if k in ic},
        })
    converged = [r for r in results if r["converged"]]
    n = len(results)
    by_status = {s: sum(r.get("status") == s for r in results)
                 for s in ("completed", "stopped", "diverged", "raised")}
    summary: Dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_file": scenario_file,
        "status": "interrupted" if interrupted else "completed",
        "status_reason": (f"interrupted (Ctrl-C) after {n} of {requested} samples"
                          if interrupted else None),
        "representation": scenario.vehicle.representation,
        "tracker": _tracker_label(scenario),
        # the errors (convergence, settling, excursion) are to x_d(t): the reference's
        # when the scenario tracks one (None: regulation to target_position)
        "reference": (None if scenario.reference is None
                      else type(scenario.reference).__name__),
        "measured_against": measured_against(scenario),
        "samples": n,
        "requested_samples": requested,
        "finished_samples": n,
        "seed": seed,
        "workers": workers,
        "executor": ("serial (in-process)" if serial else
                     type(executor).__name__ if executor is not None else "ProcessPoolExecutor"),
        "chunksize": int(chunksize),
        "sample_chunk": sample_chunk,
        "duration_s": T,
        "cpu_count": os.cpu_count(),
        "integrator": scenario.simulation.integrator,
        "accuracy": scenario.simulation.accuracy,
        "max_step_s": scenario.simulation.max_step,
        "backend": scenario.simulation.backend,
        # who stepped the samples: the compiled integrator, Drake's Simulator, or both
        # (a study whose samples are different loops), and why not the compiled one
        "stepper": " and ".join(sorted({o["stepper"] for o in outputs if o["stepper"]}))
        or None,
        "stepper_note": next((o["stepper_note"] for o in outputs if o["stepper_note"]),
                             None),
        "max_wall_time_s": budget if math.isfinite(budget) else None,
        "divergence_factor": scenario.simulation.divergence_factor,
        "position_range_m": position_range,
        "velocity_range_mps": velocity_range,
        "rate_range_radps": rate_range,
        "position_tol_m": POSITION_TOL,
        "attitude_tol_rad": ATTITUDE_TOL,
        "converged": len(converged),
        "converged_fraction": len(converged) / n if n else None,
        "raised": sum(r["error"] is not None for r in results),
        "diverged": by_status["diverged"],
        "budget_exceeded": by_status["stopped"],
        "sample_status": by_status,
        "failures": failures,
        "wall_time_s": wall,
        "simulations_per_minute": 60.0 * n / wall if wall > 0 else None,
        "settling_time_s": _dist(r["settling_time_s"] for r in converged),
        "max_excursion_m": _dist(r["max_excursion_m"] for r in results),
        "angle_travelled_rad": _dist(r["angle_travelled_rad"] for r in results),
        "steps": _dist(r["steps"] for r in results),
        "sample_wall_s": _dist(r["wall_s"] for r in results),
        # sum of the samples' wall times over the run's wall time: how many workers
        # were busy on average (near ``workers`` when the pool is kept full).
        "busy_workers": (sum(r["wall_s"] for r in results) / wall) if wall > 0 else None,
        "diagrams_built": _BUILDS - builds0 if serial else
        sum(w["diagrams_built"] for w in rss_by_worker.values()),
        "rss_mb_first": largest("rss_mb_first"),
        "rss_mb_last": largest("rss_mb_last"),
        "rss_mb_max": largest("rss_mb_max"),
        "rss_mb_growth": largest("rss_mb_growth"),
        "rss_by_worker": rss_by_worker,
    }
    if scenario.extraction.representation == "quaternion":
        neg = [r for r in results if r["initial_eta"] is not None and r["initial_eta"] < 0]
        pos = [r for r in results if r["initial_eta"] is not None and r["initial_eta"] >= 0]
        summary["quaternion_sign"] = {
            "initial_eta_negative": len(neg),
            "angle_travelled_rad_eta0_negative": _dist(r["angle_travelled_rad"] for r in neg),
            "angle_travelled_rad_eta0_positive": _dist(r["angle_travelled_rad"] for r in pos),
            "final_eta_positive": sum(r.get("final_eta", 0.0) > 0 for r in results),
        }
    summary["results"] = [{k: v for k, v in r.items() if k != "trajectory"} for r in results]
    return summary
