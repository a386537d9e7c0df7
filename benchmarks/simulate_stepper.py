"""Real-time factors of one run (issue 21 item 3): ``se3drake.run.simulate.run`` on the
compiled stepper (the default), on Drake's Simulator (``stepper="drake"``), and the bare
compiled integrator (``CompiledIntegrator.run`` alone, with the same loggers, watch
settings and 100 boundaries, no pauses), measured interleaved in one process.

    python benchmarks/simulate_stepper.py                       # every Chapter 5 loop
    python benchmarks/simulate_stepper.py --repeats 21 diagrams/thesis/fig5_2_rotation_upside_down.yaml

Per scenario: the simulated time T, the steps, then medians over ``--repeats`` rounds
(each round runs drake, then the other two, in alternating order) of the wall time of the whole
call, as real-time factors T / wall: ``drake`` and ``compiled`` (``run(...)``: kept
runner, initial state, the C run, the RunResult), ``integration`` (the compiled run's
own ``wall_time_s``, what ``summary.json``'s ``realtime_factor`` reports) and ``bare``;
``comp/bare`` is the ratio of the median wall times (``(min)``: of the fastest).  ``first`` is a ``run(...)`` that
builds its runner (the kept ones dropped; the trace and the library come from the
caches, as in a fresh ``se3drake simulate`` process).  A scenario the compiled stepper
does not run is listed with the reason.
"""

import argparse
import glob
import time
from pathlib import Path

import numpy as np

from se3drake.run import compiled_run
from se3drake.run.simulate import run
from se3drake.scenarios.tracking import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _bare(stepper, sc, T):
    """One CompiledIntegrator.run of the stepper's integrator (s of wall time)."""
    from se3drake.run.simulate import _watch
    from se3drake.scenarios.tracking import target_function
    target = (np.asarray(sc.target_position, dtype=float) if sc.reference is None
              else target_function(sc))
    watch = _watch(sc, T, lambda context: None, target, False, None, None)
    settings = watch.settings()
    x0 = stepper.initial_state(sc)
    bounds = [T * k / 100 for k in range(1, 101)]
    t0 = time.perf_counter()
    out = stepper.integrator.run(x0, bounds, **settings)
    return time.perf_counter() - t0, out


def measure(path, repeats):
    sc = load_scenario(path)
    T = float(sc.simulation.duration)
    res = run(sc, progress=False)
    if res.stepper != "compiled":
        return {"scenario": Path(path).stem, "skipped": "the compiled stepper does not run it"}
    drake = run(sc, progress=False, stepper="drake")
    assert drake.steps == res.steps and np.array_equal(drake.state, res.state)
    backend = sc.simulation.backend
    stepper = compiled_run.take(sc, backend)
    compiled_run.keep(sc, backend, stepper)
    walls = {"drake": [], "compiled": [], "integration": [], "bare": []}

    def one(kind):
        if kind == "bare":
            s = compiled_run.take(sc, backend)
            try:
                w, out = _bare(s, sc, T)
            finally:
                compiled_run.keep(sc, backend, s)
            assert out.steps == res.steps
            walls["bare"].append(w)
            return
        t0 = time.perf_counter()
        r = run(sc, progress=False, stepper=kind)
        walls[kind].append(time.perf_counter() - t0)
        if kind == "compiled":
            walls["integration"].append(r.wall_time_s)

    for i in range(repeats):          # compiled and bare each right after drake half the time
        for kind in ("drake", "compiled", "bare") if i % 2 else ("drake", "bare", "compiled"):
            one(kind)
    compiled_run.forget()
    t0 = time.perf_counter()
    run(sc, progress=False)
    first = time.perf_counter() - t0
    med = {k: float(np.median(v)) for k, v in walls.items()}
    best = {k: float(np.min(v)) for k, v in walls.items()}
    return {"scenario": Path(path).stem, "T": T, "steps": res.steps,
            **{k: T / v for k, v in med.items()}, "first": T / first,
            "ms": med, "first_ms": 1e3 * first,
            "ratio": med["compiled"] / med["bare"],
            "best_ratio": best["compiled"] / best["bare"]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="*")
    p.add_argument("--repeats", type=int, default=15)
    args = p.parse_args(argv)
    files = args.scenarios or sorted(glob.glob(str(ROOT / "diagrams/thesis/fig5_*.yaml")))
    print(f"{'scenario':38s} {'T s':>5s} {'steps':>6s} {'drake':>8s} {'compiled':>9s} "
          f"{'integr.':>8s} {'bare':>8s} {'first':>7s} {'comp/bare':>9s} {'(min)':>6s}   (x real "
          "time; wall ms drake / compiled / bare)")
    for f in files:
        r = measure(f, args.repeats)
        if "skipped" in r:
            print(f"{r['scenario']:38s} {r['skipped']}")
            continue
        ms = r["ms"]
        print(f"{r['scenario']:38s} {r['T']:5g} {r['steps']:6d} {r['drake']:8.0f} "
              f"{r['compiled']:9.0f} {r['integration']:8.0f} {r['bare']:8.0f} "
              f"{r['first']:7.0f} {r['ratio']:9.2f} {r['best_ratio']:6.2f}   "
              f"({1e3 * ms['drake']:.2f} / "
              f"{1e3 * ms['compiled']:.2f} / {1e3 * ms['bare']:.2f}; first "
              f"{r['first_ms']:.1f})", flush=True)


if __name__ == "__main__":
    main()
