"""Build and run time of large formations (issue 21 item 5): the compiled backend
compiles one program per distinct member and runs every member through it.

    python -m se3drake.studies.benchmark_formation                  # 50, 200, 1000 vehicles, ring
    python -m se3drake.studies.benchmark_formation --sizes 1000 --graph tree --duration 5
    python -m se3drake.studies.benchmark_formation --write out/     # the scenario files, for the CLI:
    se3drake simulate out/formation_ring_1000.yaml --out out/ring_1000

The formation: N identical vehicles (Table 5.1's, ModifiedTrace KR = 200, KOmega = 8) on
a square grid 2 m apart, each starting up to 0.5 m off its place (horizontal) and up to
1 m below; ``ring``: an undirected ring, every vehicle pinned with kappa = 0.5 (one
program: every member has the same structure), ``tree``: a binary leader-follower tree
(two programs: the leader and the followers).  Per size it prints the time to load and
validate the file, to build the runner (trace and compile, or read them from the cache:
``--cold`` uses an empty cache folder each time), to run ``--duration`` seconds, the
integrator's steps and the real-time factor (simulated over wall-clock seconds).
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from se3drake.run.formation_run import FormationRunner, run_formation
from se3drake.scenarios.formation import load_formation, validate_formation


def scenario_text(n, graph="ring", duration=5.0, log_period=0.05, link_delay=None):
    """A formation file of ``n`` identical vehicles (module doc)."""
    side = int(np.ceil(np.sqrt(n)))
    rng = np.random.default_rng(1)
    lines = [f"name: formation_{graph}_{n}", f"count: {n}", "template:",
             "  vehicle: {mass: 2.0, inertia: [[1.2416, 0.0, 0.0], [0.0, 1.2416, 0.0], "
             "[0.0, 0.0, 1.2416]]}",
             "  extraction: !RotationExtraction {}",
             "  tracker: !ModifiedTrace {KR: 200.0, KOmega: 8.0}",
             "overrides:"]
    for i in range(n):
        off = [2.0 * (i % side), 2.0 * (i // side), 0.0]
        pos = [off[0] + rng.uniform(-0.5, 0.5), off[1] + rng.uniform(-0.5, 0.5),
               rng.uniform(-1.0, 0.0)]
        lines.append(f"  - offset: [{off[0]}, {off[1]}, {off[2]}]")
        lines.append(f"    initial: {{position: [{pos[0]:.4f}, {pos[1]:.4f}, {pos[2]:.4f}]}}")
    if graph == "ring":
        edges = [[i, (i + 1) % n] for i in range(n)] if n > 2 else [[0, 1]][:n - 1]
        lines.append(f"graph: {{kind: consensus, kappa: 0.5, symmetric: true, "
                     f"edges: {edges}}}")
    else:
        edges = [[i, (i - 1) // 2] for i in range(1, n)]
        lines.append(f"graph: {{kind: leader_follower, leader: 0, edges: {edges}}}")
    lines.append("formation: {M1: [2.0, 2.0, 2.0], M2: [5.0, 5.0, 5.0], "
                 "K1: [1.0, 1.0, 1.0], K2: [1.5, 1.5, 1.5]}")
    lines.append("target: {position: [0.0, 0.0, -3.0]}")
    if link_delay:
        lines.append(f"link_delay: {{period: {link_delay[0]}, delay: {link_delay[1]}}}")
    lines.append(f"simulation: {{duration: {duration}, accuracy: 1.0e-4, max_step: 0.05, "
                 f"log_period: {log_period}}}")
    return "\n".join(lines) + "\n"


def measure(n, graph, duration, cold, link_delay=None):
    text = scenario_text(n, graph, duration, link_delay=link_delay)
    t0 = time.perf_counter()
    sc = load_formation(data=text)
    graph_, law = validate_formation(sc)
    t1 = time.perf_counter()
    if cold:
        os.environ["SE3DRAKE_CACHE_DIR"] = tempfile.mkdtemp(prefix="se3drake-cold-")
    runner = FormationRunner(sc, graph_, law, progress=False)
    t2 = time.perf_counter()
    res = run_formation(sc, runner=runner, graph=graph_, law=law, progress=False)
    t3 = time.perf_counter()
    tm = runner.compiled.timings if runner.compiled is not None else {}
    return {"n": n, "load_s": t1 - t0, "build_s": t2 - t1, "run_s": t3 - t2,
            "programs": tm.get("programs"), "cached": tm.get("cached"),
            "trace_s": tm.get("trace_s", 0.0), "compile_s": tm.get("compile_s", 0.0),
            "steps": res.steps, "status": res.status, "sim_s": float(res.t[-1]),
            "rtf": float(res.t[-1]) / (t3 - t2), "backend": res.backend}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000])
    p.add_argument("--graph", choices=("ring", "tree"), default="ring")
    p.add_argument("--duration", type=float, default=5.0)
    p.add_argument("--link-delay", type=float, nargs=2, metavar=("PERIOD", "DELAY"))
    p.add_argument("--cold", action="store_true", help="an empty cache folder per size")
    p.add_argument("--write", metavar="DIR", help="write the scenario files and stop")
    a = p.parse_args(argv)
    if a.write:
        Path(a.write).mkdir(parents=True, exist_ok=True)
        for n in a.sizes:
            f = Path(a.write) / f"formation_{a.graph}_{n}.yaml"
            f.write_text(scenario_text(n, a.graph, a.duration, link_delay=a.link_delay))
            print(f)
        return 0
    print(f"{'N':>5} {'load s':>7} {'build s':>8} {'programs':>8} {'cached':>6} "
          f"{'trace s':>7} {'cc s':>6} {'run s':>7} {'steps':>6} {'RTF':>7}  status")
    for n in a.sizes:
        r = measure(n, a.graph, a.duration, a.cold, a.link_delay)
        print(f"{r['n']:>5} {r['load_s']:7.2f} {r['build_s']:8.2f} {r['programs']!s:>8} "
              f"{r['cached']!s:>6} {r['trace_s']:7.2f} {r['compile_s']:6.2f} "
              f"{r['run_s']:7.2f} {r['steps']:>6} {r['rtf']:7.2f}  {r['status']} "
              f"({r['backend']}, {r['sim_s']:g} s simulated)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
