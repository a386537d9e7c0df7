"""The result objects of the verbs (:mod:`se3drake.api.verbs`): each holds the data of its
study and writes what the verb of the same name writes (``write(folder)``).

* :class:`SimulationResult` (``simulate``): the trajectory and the summary;
* :class:`LinearizationResult` (``linearize``): the eigenvalues as complex numbers;
* :class:`CompareResult`, :class:`DelayMarginResult`, :class:`MonteCarloResult`,
  :class:`RobustnessResult`: the studies' dicts, written by their report writers.

Every ``write`` prepares its folder with :func:`se3drake.core.outputs.prepare` on behalf
of its verb (a folder holding files se3drake did not write is refused unless
``force=True``; only the verb's own earlier files are replaced or removed, another verb's
are left in place) and returns the summary it wrote.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from se3drake.api.kinds import kind_named
from se3drake.core.outputs import prepare, strict_json, write_staged
from se3drake.reports.compare_report import write_comparison
from se3drake.reports.delay_margin_report import write_report as write_delay_margin
from se3drake.reports.montecarlo_report import write_report as write_montecarlo
from se3drake.reports.robustness_report import write_report as write_robustness
from se3drake.reports.stability_report import write_report as write_stability
from se3drake.reports.tune_report import write_report as write_tune
from se3drake.run.summary import ABSENT_MEANINGS
from se3drake.run.tables import csv_rows
from se3drake.studies.montecarlo import REPLAYS


def complex_array(pairs) -> Optional[np.ndarray]:
    """[[re, im], ...] (the reports' JSON form) as a complex array; None stays None."""
    if pairs is None:
        return None
    a = np.asarray(pairs, dtype=float).reshape(-1, 2)
    return a[:, 0] + 1j * a[:, 1]


@dataclass
class SimulationResult:
    """A simulated run (:func:`se3drake.simulate`).

    Attributes:
        t: sample times (N,).
        x, v: position and velocity (N, 3) in the inertial frame (z down); a formation's
            are (K, N, 3), one row block per vehicle.
        R: attitude (N, 3, 3) (formation: (K, N, 3, 3)).
        Omega: body angular velocity (N, 3).
        u: the control (N, 4) = (u1, tau1, tau2, tau3).
        summary: the numbers of ``summary.json`` (without its ``files``).
        status: ``completed``, ``stopped``, ``diverged`` or ``interrupted``.
        kind: the scenario's kind (``position``, ``path``, ``formation``), or ``loop`` for
            a :class:`~se3drake.loops.position_loop.PositionLoop` built in Python.
        raw: the underlying run result (:class:`se3drake.run.simulate.RunResult`, ...).
    """
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    R: np.ndarray
    Omega: np.ndarray
    u: np.ndarray
    summary: Dict[str, Any]
    status: str
    kind: str
    raw: Any = None

    def write(self, folder, *, plots: bool = True, meshcat: bool = False,
              force: bool = False) -> Dict[str, Any]:
        """Write what ``se3drake simulate`` writes (trajectory.csv, summary.json, the
        plots, with ``meshcat`` animation.html) into ``folder``; returns the summary.
        A loop built in Python writes trajectory.csv and summary.json."""
        out = prepare(folder, force=force, verb="simulate")
        if self.kind != "loop":
            return kind_named(self.kind).write(self.raw, out, plots=plots, meshcat=meshcat)
        summary = dict(self.summary, files=["trajectory.csv", "summary.json"])

        def write(d):
            d = Path(d)
            cols = (["t"] + [f"x{i}" for i in range(3)] + [f"v{i}" for i in range(3)]
                    + [f"R{i}{j}" for i in range(3) for j in range(3)]
                    + [f"Omega{i}" for i in range(3)] + ["u1", "tau1", "tau2", "tau3"])
            data = np.column_stack([self.t, self.x, self.v, self.R.reshape(-1, 9),
                                    self.Omega, self.u])
            table = csv_rows(cols, data)              # at most SE3DRAKE_MAX_CSV_SIZE
            (d / "trajectory.csv").write_text(table.text)
            table.note(summary)
            (d / "summary.json").write_text(strict_json(summary, absent=ABSENT_MEANINGS))
        write_staged(out, write, summary_name="summary.json")
        return summary


@dataclass
class LinearizationResult:
    """The loop linearised at hover, reduced to the tangent space of the state manifold
    (:func:`se3drake.linearize`; :mod:`se3drake.studies.stability`).

    Attributes:
        eigenvalues: the tangent eigenvalues (complex array), slowest first.
        spurious_eigenvalues: those of the embedding's normal directions (complex).
        verdict: ``asymptotically stable``, ``marginal`` or ``unstable``.
        stable: the verdict is ``asymptotically stable``.
        spectral_abscissa: max Re(eigenvalue) (1/s).
        modes: one dict per eigenvalue (damping, frequency, where it lives).
        predicted_eigenvalues: the design's prediction (complex) or None.
        report: the report dict (``stability.json``).
    """
    eigenvalues: np.ndarray
    spurious_eigenvalues: np.ndarray
    verdict: str
    stable: bool
    spectral_abscissa: float
    modes: List[Dict[str, Any]]
    predicted_eigenvalues: Optional[np.ndarray]
    report: Dict[str, Any] = field(repr=False, default_factory=dict)

    @classmethod
    def from_report(cls, report: Dict[str, Any]) -> "LinearizationResult":
        spur = complex_array(report.get("spurious_eigenvalues", []))
        return cls(complex_array(report["eigenvalues"]),
                   np.zeros(0, dtype=complex) if spur is None else spur,
                   report["verdict"], bool(report["stable"]),
                   float(report["spectral_abscissa"]), list(report.get("modes", [])),
                   complex_array(report.get("predicted_eigenvalues")), report)

    def write(self, folder, *, force: bool = False) -> Dict[str, Any]:
        """stability.json, stability.md and pole_map.png, as ``se3drake linearize``."""
        write_staged(prepare(folder, force=force, verb="linearize"),
                     lambda d: write_stability(self.report, d),
                     summary_name="stability.json")
        return self.report


@dataclass
class CompareResult:
    """Scenarios run from the same start (:func:`se3drake.compare`): ``rows`` (one dict
    per scenario: settling, errors, tilt, effort, status), ``runs`` (name, t, x, R, u,
    x_d) and the first scenario."""
    rows: List[Dict[str, Any]]
    runs: List[Any] = field(repr=False)
    first: Any = field(repr=False)
    paths: List[str] = field(default_factory=list)

    def write(self, folder, *, force: bool = False) -> List[Dict[str, Any]]:
        """comparison.json, comparison.md and comparison.png, as ``se3drake compare``."""
        write_comparison(self.rows, self.runs, self.first,
                         prepare(folder, force=force, verb="compare"),
                         command="se3drake compare " + " ".join(self.paths))
        return self.rows


@dataclass
class DelayMarginResult:
    """The sampled-data loop's delay margin (:func:`se3drake.delay_margin`)."""
    report: Dict[str, Any]

    @property
    def max_stable_delay_s(self) -> Optional[float]:
        return self.report["max_stable_delay_s"]

    @property
    def stable_at_scenario_delay(self) -> bool:
        return bool(self.report["stable_at_scenario_delay"])

    def write(self, folder, *, force: bool = False) -> Dict[str, Any]:
        """delay_margin.json, delay_margin.md and the plots, as ``se3drake delay-margin``."""
        write_staged(prepare(folder, force=force, verb="delay-margin"),
                     lambda d: write_delay_margin(self.report, d),
                     summary_name="delay_margin.json")
        return self.report


@dataclass
class MonteCarloResult:
    """The Monte Carlo study (:func:`se3drake.monte_carlo`): ``data`` is
    ``montecarlo.json``'s dict (``converged_fraction``, ``failures``, ...)."""
    data: Dict[str, Any]
    scenario: Any = field(repr=False)
    unwinding: Optional[Dict[str, Any]] = field(default=None, repr=False)

    @property
    def converged_fraction(self) -> float:
        return self.data["converged_fraction"]

    def write(self, folder, *, force: bool = False) -> Dict[str, Any]:
        """montecarlo.json, montecarlo.md, histograms.png, failures/, as ``se3drake
        montecarlo``."""
        write_montecarlo(self.data, prepare(folder, force=force, verb="montecarlo",
                                             claims=(REPLAYS,)), self.scenario,
                         unwinding=self.unwinding)
        return self.data


@dataclass
class RobustnessResult:
    """The robustness study (:func:`se3drake.robustness`): ``data`` is
    ``robustness.json``'s dict; ``spec`` the ranges varied."""
    data: Dict[str, Any]
    scenario: Any = field(repr=False)
    spec: Any = field(repr=False)

    @property
    def converged_fraction(self) -> float:
        return self.data["converged_fraction"]

    def write(self, folder, *, force: bool = False) -> Dict[str, Any]:
        """robustness.json, robustness.md, success.png, envelope.png, failures/, as
        ``se3drake robustness``."""
        write_robustness(self.data, prepare(folder, force=force, verb="robustness",
                                             claims=(REPLAYS,)), self.scenario, self.spec)
        return self.data


@dataclass
class TuneResult:
    """A tuning (:func:`se3drake.tune`): ``data`` is ``tune.json``'s dict with the tuned
    scenario under ``tuned_scenario`` (None when no point passed every check)."""
    data: Dict[str, Any]
    spec: Any = field(repr=False)
    source_text: Optional[str] = field(default=None, repr=False)

    @property
    def gains(self) -> Optional[Dict[str, float]]:
        """The tuned gains by name (``translational.K1[0]``, ``tracker.KR``)."""
        return self.data.get("gains_after")

    @property
    def scenario(self):
        """The tuned scenario (a :class:`~se3drake.scenarios.tracking.Scenario`)."""
        return self.data.get("tuned_scenario")

    def write(self, folder, *, force: bool = False) -> Dict[str, Any]:
        """tuned_scenario.yaml, cost.png, tune.md, tune.json, as ``se3drake tune``."""
        write_tune(self.data, prepare(folder, force=force, verb="tune"), self.spec,
                   self.source_text)
        return self.data


__all__ = ["SimulationResult", "LinearizationResult", "CompareResult", "DelayMarginResult",
           "MonteCarloResult", "RobustnessResult", "TuneResult", "complex_array"]
