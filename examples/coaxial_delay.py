"""Chapter 6's coaxial helicopter: how much delay the moving mass can take.

The scenario of Figure 6.3 (moving-mass command through a 0.03 s sample-and-hold,
0.2 s late) is edited in Python, one field at a time, and each variant gets its
sampled-data delay margin (the linearised loop over one sampling period, exact
derivatives) and the spectral radius of that one-period map at the thesis's 0.2 s
(below 1: stable):

* the printed moving-mass law (the thesis's stable flight) against the law with the
  mass ratio M/m that the model requires;
* the attitude gain K3 halved and doubled.

Run: python examples/coaxial_delay.py      (a few seconds; SE3DRAKE_EXAMPLES_QUICK=1: the two
laws only, the scan stopped at the first loss of stability)
"""

import copy
import os
from pathlib import Path

from se3drake.studies.delay_margin import max_stable_delay
from se3drake.studies.delay_margin_open_loop import open_loop
from se3drake.scenarios.tracking import load_scenario

QUICK = os.environ.get("SE3DRAKE_EXAMPLES_QUICK", "") not in ("", "0")   # shorter runs (the tests)

HERE = Path(__file__).resolve().parent.parent
base = load_scenario(HERE / "diagrams" / "thesis" / "fig6_3_coaxial_hil.yaml")

variants = {"printed law (Figure 6.3)": base}
sc = copy.deepcopy(base)
sc.actuator.moving_mass_law = "self_consistent"
variants["self-consistent law"] = sc
for f in () if QUICK else (0.5, 2.0):
    sc = copy.deepcopy(base)
    sc.tracker.K3 *= f
    variants[f"printed law, K3 x {f:g}"] = sc

print(f"{'variant':32s} {'margin (ms)':>12s} {'radius at 200 ms':>17s}")
for name, sc in variants.items():
    margin = max_stable_delay(sc, beyond=1.0 if QUICK else 4.0)["max_stable_delay_s"]
    radius = open_loop(sc).radius(sc.sample_and_hold.delay)
    print(f"{name:32s} {1e3 * margin:12.1f} {radius:17.6f}")
