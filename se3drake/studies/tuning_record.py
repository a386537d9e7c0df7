"""The study of the tuning record (``analysis/tuning.md``, rendered by
:mod:`se3drake.reports.tuning_record`): two loops, each tuned twice.

* Figure 5.2's loop (``thesis/fig5_2_rotation_upside_down``: Table 5.1's vehicle, Table
  5.2's and Section 5.4.1's gains) and the Crazyflie hover scenario
  (``vehicles/hover_crazyflie``: the vehicle file's mass, inertia and rotor dynamics)
  with the thesis's gains, which do not fit its inertia (J about 1.7e-5 kg m^2 against
  1.2416: the design check refuses K_R = 200, K_Omega = 8).  For the Crazyflie the tuner
  starts from the design check's inertia-scaled thesis gains (K' = K J'/J, which keep
  omega_n and zeta: :func:`se3drake.studies.design_check.design_report`), the translational
  gains Table 5.2's;
* each tuned for the upside-down recovery (the scenario's start upside down, plus random
  attitudes of the Monte Carlo sampler) and for a 2 m/s wind (the robustness study's
  constant wind of 2 m/s from a random direction per run, with rotor drag: the
  scenario's, or the robustness default 0.3 N s/m);
* before/after on held-out random attitudes the tuner did not see (another seed), and
  the wall time of each tuning.
"""

from __future__ import annotations

import copy
import time
from typing import Any, Dict, List, Optional

from se3drake.blocks.control.nested_saturation import NestedSaturation
from se3drake.scenarios.library import scenario_file
from se3drake.scenarios.robustness import RobustnessSpec
from se3drake.scenarios.tracking import UPSIDE_DOWN, load_scenario
from se3drake.scenarios.tune import TuneSpec
from se3drake.studies.design_check import design_report, design_warning
from se3drake.studies.tune import tune

#: the settings of the record: 64 tuning runs (the start and 63 random attitudes), 16
#: held-out runs, at most 10 SNOPT major iterations, 2 workers.
SETTINGS = {"samples": 63, "held_out": 16, "iterations": 10, "workers": 2}

#: the Crazyflie's runs take many more steps than Figure 5.2's (its attitude loop is much
#: faster; the record gives each tuning's wall time): 16 tuning runs for it.
CRAZYFLIE_SAMPLES = 15
QUICK = {"samples": 1, "held_out": 2, "iterations": 2, "workers": 1, "duration": 3.0}


def thesis_loop():
    sc = load_scenario(scenario_file("thesis/fig5_2_rotation_upside_down"))
    return sc, "Figure 5.2's loop (Table 5.1's vehicle, the thesis's gains)", None


def crazyflie_loop():
    """The Crazyflie hover scenario with the thesis's gains, started upside down, and
    the inertia-scaled start the tuner uses (module doc)."""
    sc = load_scenario(scenario_file("vehicles/hover_crazyflie"))
    sc.translational = NestedSaturation()
    sc.tracker = type(sc.tracker)()              # K_R = 200, K_Omega = 8
    thesis = copy.deepcopy(sc)
    warning = design_warning(thesis)
    rep = design_report(sc)
    gains = rep.get("thesis_scaled_gains") or rep.get("fit_gains")
    for k, v in gains.items():
        setattr(sc.tracker, k, float(v))
    return sc, ("the Crazyflie hover scenario (vehicles/hover_crazyflie) with the thesis's "
                "gains, K_R and K_Omega scaled with the inertia"), warning


def cases(settings: Dict[str, Any]) -> List[Dict[str, Any]]:
    out = []
    for make in (thesis_loop, crazyflie_loop):
        sc, what, warning = make()
        if make is crazyflie_loop and settings.get("samples", 0) > CRAZYFLIE_SAMPLES:
            settings = dict(settings, samples=CRAZYFLIE_SAMPLES)
        sc.initial.attitude = [list(r) for r in UPSIDE_DOWN]
        out.append({"loop": what, "case": "upside-down recovery", "scenario": sc,
                    "spec": TuneSpec(**settings), "robustness": RobustnessSpec(),
                    "design_warning": warning})
        wind = copy.deepcopy(sc)
        out.append({"loop": what, "case": "2 m/s wind", "scenario": wind,
                    "spec": TuneSpec(robustness=True, **settings),
                    "robustness": RobustnessSpec(wind_speed=[2.0, 2.0],
                                                 wind_direction_deg=[0.0, 360.0]),
                    "design_warning": warning})
    return out


def record_study(quick: bool = False, settings: Optional[Dict[str, Any]] = None,
                 stream=None) -> Dict[str, Any]:
    """Every case tuned (module doc): {"cases": [...], "settings", "total_wall_time_s"}."""
    s = dict(QUICK if quick else SETTINGS, **(settings or {}))
    t0 = time.perf_counter()
    rows = []
    for c in cases(s):
        res = tune(c["scenario"], c["spec"], robustness=c["robustness"], progress=True,
                   stream=stream)
        res.pop("tuned_scenario", None)
        rows.append({"loop": c["loop"], "case": c["case"], "design_warning":
                     c["design_warning"], "result": res})
    return {"cases": rows, "settings": s, "total_wall_time_s": time.perf_counter() - t0}
