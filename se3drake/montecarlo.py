"""Almost-global stability by Monte Carlo: ``se3drake montecarlo``.

    se3drake montecarlo SCENARIO.yaml --samples N [--seed S] [--workers W] [--out DIR]
        [--duration T] [--position-range P] [--velocity-range V] [--rate-range W]
        [--compare-unwinding] [--progress]
    python -m se3drake.montecarlo --report      # regenerates analysis/montecarlo.md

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
    :mod:`se3drake.limits`) at a time, as the pool needs them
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

Classification and the runs (:mod:`se3drake.montecarlo_runner`)
    Each sample runs on a :class:`~se3drake.montecarlo_runner.SampleRunner`: the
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
        from se3drake.montecarlo import run_montecarlo
        from se3drake.montecarlo_report import write_report
        from se3drake.scenario import load_scenario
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
    :mod:`se3drake.robustness` is such a study (plant and wind parameters per sample).

Unwinding (:func:`unwinding_comparison`)
    S^3 covers SO(3) twice, and continuous feedback on S^3 that stabilises
    ``Q = I`` must unwind (Bhat and Bernstein 2000): started at the hover
    attitude but with the opposite quaternion (error ``eta`` near -1), Wen's
    ``QuaternionPD`` (``sign: wen``) rotates the vehicle by almost ``2 pi`` before
    settling, and the thrust sweeping around moves it away from its hover point;
    the discontinuous ``sign: short_way`` law rotates by about the physical
    attitude error.  The comparison measures the angle travelled and the position
    excursion of both.

Reports (:mod:`se3drake.montecarlo_report`)
    This module computes and returns dicts; ``montecarlo.json``, ``montecarlo.md``,
    the plots, the replay files and ``analysis/montecarlo.md`` are written by
    :mod:`se3drake.montecarlo_report` (its names stay importable from here).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import signal
import socket
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional

import numpy as np
from tqdm import tqdm

from .attitude_stabilizer import QuaternionPD
from .geometry import quat_from_axis_angle, quat_multiply, quat_to_rotation
from .montecarlo_runner import (ATTITUDE_TOL, CHUNKS, MAX_STEPS, POSITION_TOL,  # noqa: F401
                                SampleRunner, initial_condition, rss_mb)
from .limits import limit
from .scenario import Scenario, dump_scenario, load_scenario, validate

ROOT = Path(__file__).resolve().parent.parent


DEFAULT_POSITION_RANGE = 2.0
DEFAULT_VELOCITY_RANGE = 1.0
DEFAULT_RATE_RANGE = 1.0


# --------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------
def uniform_quaternion(rng) -> np.ndarray:
    """A unit quaternion uniform on S^3 (so sigma(Q) is uniform on SO(3)): a normalised
    4-D standard Gaussian.  The sign is the drawn one (eta < 0 half of the time)."""
    while True:
        g = rng.standard_normal(4)
        n = float(np.linalg.norm(g))
        if n > 1e-12:
            return g / n


def uniform_quaternions(rng, n) -> np.ndarray:
    """n quaternions from :func:`uniform_quaternion` (n, 4)."""
    return np.array([uniform_quaternion(rng) for _ in range(int(n))]).reshape(-1, 4)


def draw_initial_conditions(scenario: Scenario, samples: int, seed: int,
                            position_range=DEFAULT_POSITION_RANGE,
                            velocity_range=DEFAULT_VELOCITY_RANGE,
                            rate_range=DEFAULT_RATE_RANGE) -> List[Dict[str, Any]]:
    """The samples' initial states (see the module doc), as plain dicts.

    Each dict has ``index``, ``position``, ``velocity``, ``quaternion`` (scalar first,
    the drawn sign), ``attitude`` (R = sigma(Q) as a list of rows) and
    ``angular_velocity``.  Sample k does not depend on ``samples``.
    """
    rng = np.random.default_rng(seed)
    xbar = goal_point(scenario)
    out = []
    for k in range(int(samples)):
        Q = uniform_quaternion(rng)
        x = xbar + rng.uniform(-position_range, position_range, 3)
        v = rng.uniform(-velocity_range, velocity_range, 3)
        w = rng.uniform(-rate_range, rate_range, 3)
        out.append({"index": k, "position": x.tolist(), "velocity": v.tolist(),
                    "quaternion": Q.tolist(), "attitude": quat_to_rotation(Q).tolist(),
                    "angular_velocity": w.tolist()})
    return out


def goal_point(scenario: Scenario) -> np.ndarray:
    """The centre of the sampled positions: x_d(0), where the errors are measured from
    (the target, a !Hover reference's point, or a moving reference's start)."""
    from .simulate import target_function
    return np.asarray(target_function(scenario)(0.0), dtype=float)


def measured_against(scenario: Scenario) -> str:
    """What a sample's position error is measured against, in words (the report's)."""
    from .compare import goal_text
    return goal_text(scenario)


def _draw_one(rng, xbar, k, position_range, velocity_range, rate_range) -> Dict[str, Any]:
    """Sample k from ``rng``: the draws of :func:`draw_initial_conditions`, in its order."""
    Q = uniform_quaternion(rng)
    x = xbar + rng.uniform(-position_range, position_range, 3)
    v = rng.uniform(-velocity_range, velocity_range, 3)
    w = rng.uniform(-rate_range, rate_range, 3)
    return {"index": k, "position": x.tolist(), "velocity": v.tolist(),
            "quaternion": Q.tolist(), "attitude": quat_to_rotation(Q).tolist(),
            "angular_velocity": w.tolist()}


def iter_initial_conditions(scenario: Scenario, samples: int, seed: int,
                            position_range=DEFAULT_POSITION_RANGE,
                            velocity_range=DEFAULT_VELOCITY_RANGE,
                            rate_range=DEFAULT_RATE_RANGE,
                            chunk: Optional[int] = None) -> Iterator[List[Dict[str, Any]]]:
    """The samples of :func:`draw_initial_conditions`, drawn lazily: lists of at most
    ``chunk`` (default ``limit("SAMPLE_CHUNK")``) dicts, each list drawn when it is asked
    for, from one generator, so their concatenation is exactly the eager draw."""
    chunk = int(limit("SAMPLE_CHUNK") if chunk is None else chunk)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    rng = np.random.default_rng(seed)
    xbar = goal_point(scenario)
    k, n = 0, int(samples)
    while k < n:
        m = min(chunk, n - k)
        yield [_draw_one(rng, xbar, k + i, position_range, velocity_range, rate_range)
               for i in range(m)]
        k += m


def _dist(values) -> Dict[str, Any]:
    """min / median / p90 / max (and n) of the non-None values."""
    a = np.array([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"n": 0, "min": None, "median": None, "p90": None, "max": None}
    return {"n": int(a.size), "min": float(a.min()), "median": float(np.median(a)),
            "p90": float(np.percentile(a, 90)), "max": float(a.max())}


# --------------------------------------------------------------------------
# The work unit: one diagram per process, a chunk of samples
# --------------------------------------------------------------------------
#: This process's runners, keyed by (thread, scenario YAML, duration, max_steps): one
#: diagram per worker thread (a Simulator must not be shared by two threads; Dask
#: workers run tasks in threads).
_RUNNERS: Dict[tuple, SampleRunner] = {}
#: Diagrams built by this process (for the memory test and the report).
_BUILDS = 0
_MAX_CACHED = 8


def _runner(scenario_yaml: str, duration: float, max_steps: int):
    global _BUILDS
    key = (threading.get_ident(), scenario_yaml, float(duration), int(max_steps))
    r = _RUNNERS.get(key)
    if r is not None:
        return r, False
    if len(_RUNNERS) >= _MAX_CACHED:
        _RUNNERS.pop(next(iter(_RUNNERS)))
    r = SampleRunner(load_scenario(data=scenario_yaml), duration, max_steps)
    _RUNNERS[key] = r
    _BUILDS += 1
    return r, True


def _ignore_sigint():
    """Initializer of the pool's worker processes: Ctrl-C is the parent's to handle (it
    keeps the finished samples and stops the workers), so a SIGINT sent to the whole
    process group does not kill a worker in the middle of a sample."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class SampleSetup:
    """What a study built on :func:`run_montecarlo` does per sample (module doc).

    The base class is the Monte Carlo's own study: random initial states, the
    scenario unchanged, the runner's record.  Subclasses override any of the
    methods; instances are pickled to the workers with every task.
    """
    #: the study's name in the replay files' names and headers.
    label = "Monte Carlo"
    #: suffix of a replay scenario's name (``<scenario>_<suffix>_seedS_sampleK``).
    name_suffix = "mc"
    #: pass ``keep_trajectory=True`` to the runner (``record`` must drop it).
    keep_trajectory = False

    def draw(self, scenario: Scenario, samples: int, seed: int, chunk: int,
             position_range=DEFAULT_POSITION_RANGE, velocity_range=DEFAULT_VELOCITY_RANGE,
             rate_range=DEFAULT_RATE_RANGE) -> Iterator[List[Dict[str, Any]]]:
        """The samples, lazily, in lists of at most ``chunk``; each dict has
        ``index`` and the keys of an initial state (:func:`draw_initial_conditions`)."""
        return iter_initial_conditions(scenario, samples, seed, position_range,
                                       velocity_range, rate_range, chunk=chunk)

    def scenario(self, base: Scenario, sample: Dict[str, Any]) -> Scenario:
        """The scenario sample ``sample`` runs (``base`` must not be modified)."""
        return base

    def record(self, rec: Dict[str, Any], sample: Dict[str, Any]) -> Dict[str, Any]:
        """The study's record of a sample from the runner's ``rec``."""
        return rec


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
                   setup: Optional[SampleSetup] = None) -> Dict[str, Any]:
    """Run a chunk of samples in this process: the unit of work sent to an executor.

    Builds the scenario's diagram on this process's first call (then reuses it) and
    returns ``{"pid", "host", "built", "rss": [(time, MB), ...], "results": [...]}``,
    with the RSS read before the first sample and after each one.  ``max_wall_time``
    is each sample's wall-clock budget (s; default the scenario's).  With ``setup``
    (a :class:`SampleSetup`) each sample runs ``setup.scenario(base, sample)``, on
    this process's cached runner of that scenario, and its record is
    ``setup.record(...)``; ``built`` counts the diagrams built for the chunk.
    """
    before = rss_mb()
    if setup is None:
        runner, built = _runner(scenario_yaml, duration, max_steps)
    else:
        base, built = _base(scenario_yaml), 0
    rss = [(time.time(), rss_mb())]
    results = []
    for ic in ics:
        if setup is None:
            rec = runner.simulate(ic, max_wall_time=max_wall_time)
        else:
            t0 = time.perf_counter()
            text = dump_scenario(setup.scenario(base, ic))
            runner, new = _runner(text, duration, max_steps)
            build_s = time.perf_counter() - t0
            built += int(new)
            rec = setup.record(runner.simulate(ic, keep_trajectory=setup.keep_trajectory,
                                               max_wall_time=max_wall_time), ic)
            rec["build_s"] = build_s           # the sample's scenario built (0 if cached)
        rec["rss_mb"] = rss_mb()
        rss.append((time.time(), rec["rss_mb"]))
        results.append(rec)
    return {"pid": os.getpid(), "host": socket.gethostname(), "built": built,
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


def _stop_pool(ex):
    """Stop a ProcessPoolExecutor now: cancel the queued work, do not wait for it, and
    terminate the worker processes still busy with a task.  A second Ctrl-C while it
    does so is ignored (in the main thread), so the pool is never left half stopped."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        _terminate_pool(ex)
    finally:
        if main and previous is not None:
            signal.signal(signal.SIGINT, previous)


def _terminate_pool(ex):
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            if p.is_alive():
                p.terminate()
        except (OSError, ValueError, AttributeError):
            pass
    deadline = time.monotonic() + 5.0
    for p in procs:
        try:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
        except (OSError, ValueError, AttributeError, AssertionError):
            pass


def _tracker_label(sc: Scenario):
    tk = sc.tracker
    extra = f", sign={tk.sign}" if isinstance(tk, QuaternionPD) else f", form={tk.form}"
    return f"{type(tk).__name__}({extra[2:]})"


def run_montecarlo(scenario: Scenario, samples: int, seed: int = 0, *, executor=None,
                   workers: Optional[int] = None, duration: Optional[float] = None,
                   position_range=DEFAULT_POSITION_RANGE, velocity_range=DEFAULT_VELOCITY_RANGE,
                   rate_range=DEFAULT_RATE_RANGE, chunksize: Optional[int] = None,
                   progress: Optional[bool] = None, stream=sys.stderr,
                   max_steps: int = MAX_STEPS, mp_context=None,
                   scenario_file: Optional[str] = None,
                   initial_conditions: Optional[List[Dict[str, Any]]] = None,
                   backend: Optional[str] = None, max_wall_time: Optional[float] = None,
                   partial: bool = False, sample_chunk: Optional[int] = None,
                   setup: Optional[SampleSetup] = None,
                   max_tasks_per_child: Optional[int] = None,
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
    Returns:
        The dict written to ``montecarlo.json`` (see
        :func:`se3drake.montecarlo_report.write_report`).
    """
    if backend is not None:
        from .simulate import check_backend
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
                    take(simulate_chunk(text, T, ch, max_steps, budget, setup), ch)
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
                                          budget, setup)] = ch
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
            "replay": f"failures/sample_{r['index']:05d}.yaml",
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


# --------------------------------------------------------------------------
# Replays
# --------------------------------------------------------------------------
def failure_scenario(scenario: Scenario, ic: Dict[str, Any], duration: float,
                     reason: Optional[str] = None, seed=None,
                     setup: Optional[SampleSetup] = None) -> Scenario:
    """The scenario with a sample's initial state and the Monte Carlo duration (with
    ``setup``: the sample's scenario, ``setup.scenario(scenario, ic)``)."""
    setup = SampleSetup() if setup is None else setup
    sc = copy.deepcopy(setup.scenario(scenario, ic))
    sc.initial = initial_condition(ic, scenario.vehicle.representation)
    sc.simulation.duration = float(duration)
    sc.name = f"{scenario.name}_{setup.name_suffix}" + \
        (f"_seed{seed}" if seed is not None else "") + f"_sample{int(ic['index']):05d}"
    why = " ".join(str(reason or "").split())
    if len(why) > 300:
        why = why[:297] + "..."
    sc.description = (f"{setup.label} sample {int(ic['index'])} of {scenario.name}"
                      + (f" (seed {seed})" if seed is not None else "") + f": {why}")
    return sc


# --------------------------------------------------------------------------
# Unwinding
# --------------------------------------------------------------------------
def unwinding_comparison(base: Scenario, perturbation_rad=0.2, axis=(1.0, 0.0, 0.0),
                         duration=40.0, signs=("wen", "short_way")) -> Dict[str, Any]:
    """Quaternion unwinding: Wen's law against ``short_way`` from eta near -1.

    The vehicle starts at rest at its hover point, at the hover attitude rotated by
    ``perturbation_rad`` about the body ``axis``, but with the *opposite* quaternion:
    ``Q0 = -Qbar * (cos(d/2), sin(d/2) a)``, so the quaternion error is
    ``Q_d^-1 Q0 = -(cos(d/2), sin(d/2) a)``, ``eta = -cos(d/2)``: the physical attitude
    error is ``d``.  Each law in ``signs`` runs from there (same gains as the base).

    Returns:
        dict with the start and, per law, ``angle_travelled_rad`` (integral of
        ``|Omega| dt``), ``max_excursion_m`` (largest ``||x - xbar||``), the initial and
        final ``eta``, the final errors and the trajectory (t, angle travelled so far,
        ``||x - xbar||``, eta) for plotting.
    """
    validate(base)
    if not isinstance(base.tracker, QuaternionPD):
        raise ValueError("unwinding_comparison needs a quaternion loop (QuaternionPD tracker)")
    xbar = np.asarray(base.target_position, dtype=float)
    Qbar = base.extraction.check().hover_quaternion(xbar)
    dQ = quat_from_axis_angle(np.asarray(axis, dtype=float), perturbation_rad)
    Q0 = -quat_multiply(Qbar, dQ)
    ic = {"index": 0, "position": xbar.tolist(), "velocity": [0.0, 0.0, 0.0],
          "quaternion": Q0.tolist(), "attitude": quat_to_rotation(Q0).tolist(),
          "angular_velocity": [0.0, 0.0, 0.0]}
    out = {"scenario": base.name, "perturbation_rad": float(perturbation_rad),
           "axis": [float(a) for a in axis], "initial_quaternion": Q0.tolist(),
           "hover_quaternion": Qbar.tolist(), "initial_eta": float(Qbar @ Q0),
           "duration_s": float(duration), "laws": {}}
    for sign in signs:
        sc = copy.deepcopy(base)
        sc.tracker = QuaternionPD(KQ=base.tracker.KQ, KOmega=base.tracker.KOmega, sign=sign)
        sc.name = f"{base.name}_{sign}"
        runner = SampleRunner(sc, duration)
        rec = runner.simulate(ic, keep_trajectory=True)
        tr = rec.pop("trajectory")
        t, S = tr["t"], tr["state"]
        W = np.linalg.norm(S[:, 10:13], axis=1)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (W[1:] + W[:-1]) * np.diff(t))])
        Q = S[:, 6:10] / np.linalg.norm(S[:, 6:10], axis=1, keepdims=True)
        rec["trajectory"] = {"t": t.tolist(), "angle_travelled_rad": cum.tolist(),
                             "distance_m": np.linalg.norm(S[:, 0:3] - xbar, axis=1).tolist(),
                             "eta": (Q @ Qbar).tolist()}
        rec.pop("rss_mb", None)
        out["laws"][sign] = rec
    return out


def paired_sign_comparison(wen: Dict[str, Any], short: Dict[str, Any]) -> Dict[str, Any]:
    """Wen's law against the short-way law on the same samples, split by the sign of the
    initial quaternion error eta0 (the two runs must share seed and samples)."""
    a, b = wen["results"], short["results"]
    if [r["index"] for r in a] != [r["index"] for r in b]:
        raise ValueError("paired_sign_comparison needs runs over the same samples")
    out: Dict[str, Any] = {}
    for name, keep in (("eta0_negative", lambda e: e < 0), ("eta0_nonnegative", lambda e: e >= 0)):
        idx = [i for i, r in enumerate(a) if r["initial_eta"] is not None
               and keep(r["initial_eta"])]
        row = {"n": len(idx)}
        for law, res in (("wen", a), ("short_way", b)):
            sel = [res[i] for i in idx]
            row[law] = {"converged": sum(r["converged"] for r in sel),
                        "angle_travelled_rad": _dist(r["angle_travelled_rad"] for r in sel),
                        "max_excursion_m": _dist(r["max_excursion_m"] for r in sel),
                        "settling_time_s": _dist(r["settling_time_s"] for r in sel)}
        out[name] = row
    out["wen_failures"] = [
        {"index": ra["index"], "initial_eta": ra["initial_eta"], "reason": ra["reason"],
         "wen_max_excursion_m": ra["max_excursion_m"],
         "wen_angle_travelled_rad": ra["angle_travelled_rad"],
         "short_way_converged": rb["converged"],
         "short_way_settling_time_s": rb["settling_time_s"],
         "short_way_max_excursion_m": rb["max_excursion_m"],
         "short_way_angle_travelled_rad": rb["angle_travelled_rad"]}
        for ra, rb in zip(a, b) if not ra["converged"]]
    return out


# --------------------------------------------------------------------------
# Memory: one diagram reused against one diagram per sample
# --------------------------------------------------------------------------
def _memory_probe(scenario_yaml: str, mode: str, samples: int, duration: float, seed: int):
    sc = load_scenario(data=scenario_yaml)
    ics = draw_initial_conditions(sc, samples, seed)
    rss0 = rss_mb()
    trace = []
    wall0 = time.perf_counter()
    runner = SampleRunner(sc, duration) if mode == "reuse" else None
    for ic in ics:
        if mode == "rebuild":
            runner = SampleRunner(sc, duration)
        runner.simulate(ic)
        trace.append(rss_mb())
    return {"mode": mode, "samples": samples, "duration_s": duration,
            "rss_mb_before_build": rss0, "rss_mb_trace": trace,
            "rss_mb_growth": trace[-1] - trace[0],
            "rss_mb_per_sample": float(np.polyfit(np.arange(len(trace)), trace, 1)[0])
            if len(trace) > 1 else 0.0,
            "wall_s": time.perf_counter() - wall0}


def memory_comparison(scenario: Scenario, samples=40, duration=1.0, seed=0) -> Dict[str, Any]:
    """RSS over ``samples`` runs, each mode in a fresh process: one diagram reset per
    sample (``reuse``) against a new diagram per sample (``rebuild``)."""
    text = dump_scenario(scenario)
    out = {}
    for mode in ("reuse", "rebuild"):
        with ProcessPoolExecutor(max_workers=1) as ex:
            out[mode] = ex.submit(_memory_probe, text, mode, samples, duration, seed).result()
    return out


# --------------------------------------------------------------------------
# The rotation loop's damping
# --------------------------------------------------------------------------
def rotation_damping_check(sc: Scenario, n_check=4, seed=1, duration=25.0) -> Dict[str, Any]:
    """Why the rotation loop travels a large angle: (5.3) linearised at I per axis,
    J theta'' + K_Omega theta' + K_R (A - a_i) theta = 0, and its damping ratios; and the
    angle travelled by the first ``n_check`` samples (``seed``, ``duration``) with the
    scenario's rate gain and with five times it."""
    st = sc.tracker.check()
    J = float(np.asarray(sc.vehicle.inertia, dtype=float)[0, 0])
    A = float(np.sum(st._a))
    zeta = [st.KOmega / (2.0 * np.sqrt(J * st.KR * (A - a))) for a in st._a]
    # The same first samples with five times the rate gain (damping ratio ~0.9).
    ics = draw_initial_conditions(sc, n_check, seed)
    stiff = copy.deepcopy(sc)
    stiff.tracker.KOmega = 5.0 * st.KOmega
    base_r, stiff_r = SampleRunner(sc, duration), SampleRunner(stiff, duration)
    a0 = [base_r.simulate(ic)["angle_travelled_rad"] for ic in ics]
    a1 = [stiff_r.simulate(ic)["angle_travelled_rad"] for ic in ics]
    return {"J": J, "KR": st.KR, "KOmega": st.KOmega, "a": st._a, "A": A, "zeta": zeta,
            "angle_travelled_rad": a0, "angle_travelled_rad_stiff": a1,
            "stiff_zeta": 5.0 * zeta[1]}


# --------------------------------------------------------------------------
# The reports' names, importable from here as before
# --------------------------------------------------------------------------
#: Defined in :mod:`se3drake.montecarlo_report`, which imports this module: looked up
#: there on first use (PEP 562) instead of imported here, which would be circular.
_REPORT_NAMES = frozenset({
    "write_report", "write_failures", "summary_markdown", "plot_histograms",
    "unwinding_markdown", "plot_unwinding", "paired_markdown", "rotation_damping_markdown",
    "throughput_note", "report", "main", "REPORT_COMMAND", "REPORT_RUNS"})


def __getattr__(name):
    if name in _REPORT_NAMES:
        from . import montecarlo_report
        return getattr(montecarlo_report, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _REPORT_NAMES)


if __name__ == "__main__":           # python -m se3drake.montecarlo --report
    from se3drake.montecarlo_report import main
    sys.exit(main())
