"""Chapter 6's full rotor model (fig6_3_coaxial_hil, 60 s, radau3 at 1e-4): the stiff
compiled integrator (se3drake.run.stiff_scenario.run_stiff) against se3drake.run.simulate.run
on the Drake path, interleaved, median of ``--repeat`` runs of each, in one process
(the loop's trace and library from the cache; a first untimed run of each warms it).

Reported per path: the integration's wall time (RunResult.wall_time_s, the same
definition on both paths), the whole call (building the loop from the cache, the
initial state, the run, the result) and the real-time factors; with ``--reference``,
the position error of both against runge_kutta5 at accuracy 1e-10 (max over the
logged trajectory and at the end).

Run: python benchmarks/stiff_ch6.py [--repeat 3] [--reference]
"""

import argparse
import copy
import statistics
import time

import numpy as np

from se3drake.run.simulate import run
from se3drake.run.stiff_scenario import run_stiff
from se3drake.scenarios.tracking import load_scenario

HIL = "diagrams/thesis/fig6_3_coaxial_hil.yaml"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reference", action="store_true")
    args = ap.parse_args()
    sc = load_scenario(HIL)
    T = sc.simulation.duration
    paths = {"drake radau3 (simulate.run)": lambda: run(sc, progress=False),
             "stiff compiled (run_stiff)": lambda: run_stiff(sc)}
    for f in paths.values():
        f()                                        # warm: cache, first-call costs
    times = {k: ([], []) for k in paths}
    results = {}
    for _ in range(args.repeat):
        for name, f in paths.items():
            t0 = time.perf_counter()
            res = f()
            call = time.perf_counter() - t0
            times[name][0].append(res.wall_time_s)
            times[name][1].append(call)
            results[name] = res
    for name, (integ, call) in times.items():
        mi, mc = statistics.median(integ), statistics.median(call)
        res = results[name]
        print(f"{name}: {res.steps} steps; integration {mi:.4f} s ({T / mi:.0f}x real time), "
              f"whole call {mc:.4f} s ({T / mc:.0f}x); runs {[f'{v:.4f}' for v in integ]} / "
              f"{[f'{v:.4f}' for v in call]}")
    if args.reference:
        rs = copy.deepcopy(sc)
        rs.simulation.integrator, rs.simulation.accuracy = "runge_kutta5", 1e-10
        ref = run(rs, progress=False)
        for name, res in results.items():
            e = np.linalg.norm(res.x - ref.x, axis=1)
            print(f"{name}: position error vs runge_kutta5 at 1e-10 ({ref.steps} steps): max "
                  f"{e.max():.3g} m at t = {res.t[e.argmax()]:.2f} s, final {e[-1]:.3g} m; "
                  f"final state max |dx| {np.abs(res.state[-1] - ref.state[-1]).max():.3g}")
        a, b = results.values()
        print(f"stiff vs drake radau3: max position difference "
              f"{np.linalg.norm(a.x - b.x, axis=1).max():.3g} m, final state max |dx| "
              f"{np.abs(a.state[-1] - b.state[-1]).max():.3g}")


if __name__ == "__main__":
    main()
