"""The table of scenario kinds: how each kind of scenario file is loaded, run, summarised,
written and analysed, in one place, for every verb and for ``se3drake report``.

Three kinds share the verbs (:mod:`se3drake.scenarios.kinds` decides which a file is,
from its top-level keys):

* :class:`PositionLoopKind`: the two-stage position loop of Figure 4.1
  (:mod:`se3drake.scenarios.tracking`, :mod:`se3drake.run.simulate`);
* :class:`PathFollowingKind`: Chapter 3's path-following controller
  (:mod:`se3drake.scenarios.path`, :mod:`se3drake.run.path_run`);
* :class:`FormationKind`: N vehicles on a graph (:mod:`se3drake.scenarios.formation`,
  :mod:`se3drake.run.formation_run`).

Each kind is a :class:`ScenarioKind`: ``load`` (read and validate a file), ``describe``
(the "running ..." line), ``warnings`` (what a user should know before the run),
``run``, ``summarize`` (the summary without files), ``write`` (the outputs into an
``--out`` folder), ``printed_keys`` (what ``simulate`` prints), ``show`` (the file with
every default), and the analyses it supports (``linearize``, ``delay_margin``,
``montecarlo``); an analysis a kind has no meaning for raises an InputError that says
so.  A new kind is one new subclass added to :data:`KINDS`.

This table joins the layers below it (scenarios, run, studies, reports), so it sits
above them, in the API layer, with the verbs (:mod:`se3drake.api.verbs`).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Dict, Optional, Sequence, Tuple

from se3drake.core.errors import InputError
from se3drake.reports.run_outputs import (write_formation_outputs, write_outputs,
                                          write_path_outputs)
from se3drake.run.batch import SIMULATE_STEPPERS, check_stepper
from se3drake.run.compiled_run import fallback_notice
from se3drake.run.formation_run import FormationRunResult, run_formation, summarize_formation
from se3drake.run.path_run import PathRunResult, run_path_scenario, summarize_path
from se3drake.run.simulate import RunResult, run
from se3drake.run.summary import summarize
from se3drake.scenarios.formation import (FormationScenario, FormationScenarioError,
                                          load_formation, validate_formation)
from se3drake.scenarios import library
from se3drake.scenarios.kinds import scenario_kind
from se3drake.scenarios.vehicles import check_not_vehicle_file
from se3drake.scenarios.path import (PathScenario, PathScenarioError, bound_warning,
                                     build_law, dump_path_scenario, load_path_scenario,
                                     validate_path_scenario)
from se3drake.scenarios.show import (header_for, read_robustness, read_tune_block,
                                     show_position_text, show_text)
from se3drake.scenarios.tracking import Scenario, load_scenario, validate
from se3drake.scenarios.validation import read_scenario_text
from se3drake.reports.delay_margin_report import write_report as write_delay_margin_report
from se3drake.reports.formation_analysis_report import write_delay_report
from se3drake.studies.delay_margin import delay_margin_report, parse_scale_gains
from se3drake.studies.design_check import design_warning
from se3drake.studies.formation_analysis import delay_margin_formation, linearize_formation
from se3drake.studies.stability import linearize_scenario


def drake_stepper(stepper, what):
    """A kind that runs on Drake's Simulator only: ``stepper`` checked, and the notice
    when the compiled stepper was asked for."""
    if check_stepper(stepper, SIMULATE_STEPPERS) != "drake" and stepper is not None:
        sys.stderr.write(fallback_notice(f"it runs position-loop scenarios, not {what}"))


#: the verbs beyond simulate that take a formation file too (FormationKind's own).
FORMATION_VERBS = ("linearize", "delay-margin")


class ScenarioKind:
    """One kind of scenario file: the steps every verb goes through (see the module)."""

    #: the kind's name, as :func:`se3drake.scenarios.kinds.scenario_kind` returns it.
    name: str = ""
    #: the loaded scenario's type.
    scenario_type: type = object
    #: the run result's type.
    result_type: type = object
    #: the summary keys ``se3drake simulate`` prints.
    PRINTED_KEYS: Tuple[str, ...] = ()

    def read(self, path):
        """The scenario of ``path`` as its loader checks it (``show-scenario``,
        ``linearize``)."""
        raise NotImplementedError

    def load(self, path, duration: Optional[float] = None):
        """The scenario of ``path``, validated for a run (``duration``: a ``--duration``
        override)."""
        raise NotImplementedError

    def describe(self, sc, duration: Optional[float]) -> str:
        """The line shown before a run."""
        T = sc.simulation.duration if duration is None else duration
        return f"running {sc.name} for {T:g} s"

    def warnings(self, sc) -> Sequence[str]:
        """What a user should know before the run (empty: nothing)."""
        return ()

    def run(self, sc, *, duration=None, backend=None, max_wall_time=None, progress=None,
            partial=True, stepper=None):
        """Run ``sc``; ``stepper``: ``compiled`` (default) or ``drake``
        (:func:`se3drake.run.simulate.run`; the kinds other than the position loop run on
        Drake's Simulator, with a one-line notice when ``compiled`` was asked for)."""
        raise NotImplementedError

    def summarize(self, res) -> Dict[str, Any]:
        raise NotImplementedError

    def write(self, res, out, *, plots=True, meshcat=False) -> Dict[str, Any]:
        """Write the outputs of ``res`` into ``out`` (a path or a prepared OutputDir);
        returns the summary."""
        raise NotImplementedError

    def printed_keys(self, summary) -> Tuple[str, ...]:
        return self.PRINTED_KEYS

    def show(self, sc) -> str:
        """The text of ``show-scenario``: a file that runs as it is, every ``!Tag`` kept,
        every optional key listed commented (:mod:`se3drake.scenarios.show`)."""
        return show_text(sc, header=header_for(self.name))

    def not_for(self, verb, path) -> InputError:
        return InputError(f"{path}: {verb} does not apply to a {self.name} scenario")

    def linearize(self, sc, path=None) -> Dict[str, Any]:
        """The stability report at the equilibrium (the JSON of ``stability.json``)."""
        raise self.not_for("linearize", path)

    def linearize_text(self, rep) -> str:
        """The line ``se3drake linearize`` prints."""
        return (f"{rep['scenario']}: {rep['verdict']} (spectral abscissa "
                f"{rep['spectral_abscissa']:.4g} 1/s, {len(rep['eigenvalues'])} tangent "
                f"eigenvalues, {len(rep['spurious_eigenvalues'])} spurious normal ones)")

    def delay_margin_options(self, sc, path, scale_gains=None):
        """Check the options of ``delay-margin`` against the scenario before any work;
        returns the parsed gain scaling (or None)."""
        raise self.not_for("delay-margin", path)

    def delay_margin(self, sc, *, scale_gains=None, max_delay=None, simulate=True):
        raise NotImplementedError

    def write_delay_margin(self, rep, folder):
        raise NotImplementedError

    def delay_margin_text(self, rep) -> str:
        raise NotImplementedError


def _simulation_lines(rep):
    return [f"  simulation at {r['delay_over_margin']:g} x margin: {r['observed']} "
            f"(predicted {'stable' if r['predicted_stable'] else 'unstable'})"
            for r in (rep.get("simulation_check") or {}).get("runs", [])]


class PositionLoopKind(ScenarioKind):
    """The position loop of Figure 4.1 (a scenario without ``path`` or ``vehicles``)."""

    name = "position"
    scenario_type = Scenario
    result_type = RunResult
    PRINTED_KEYS = ("status", "reached_target", "final_position_error_m",
                    "max_position_error_m", "settling_time_s", "final_attitude_error_rad",
                    "max_thrust_N", "max_torque_Nm", "wall_time_s")
    TRACKING_KEYS = ("reference", "tracking_error_from_s", "rms_tracking_error_m",
                     "max_tracking_error_m")

    def read(self, path):
        sc = load_scenario(path)
        sc._robustness = read_robustness(path)    # the block load_scenario checks, kept
        sc._tune = read_tune_block(path)
        return sc

    def load(self, path, duration=None):
        sc = load_scenario(path)
        validate(sc, duration=duration)
        return sc

    def describe(self, sc, duration):
        T = sc.simulation.duration if duration is None else duration
        return (f"running {sc.name} for {T:g} s ({sc.vehicle.representation} plant, "
                f"{type(sc.translational).__name__} -> {type(sc.extraction).__name__} -> "
                f"{type(sc.tracker).__name__})")

    def warnings(self, sc):
        """The design check (:func:`se3drake.studies.design_check.design_warning`): one
        line when the attitude loop is far faster than max_step and the actuators
        follow, or far slower than the translational loop, with the gains that fit."""
        w = design_warning(sc)
        return (w,) if w else ()

    def run(self, sc, *, duration=None, backend=None, max_wall_time=None, progress=None,
            partial=True, stepper=None):
        return run(sc, duration=duration, progress=progress, backend=backend,
                   partial=partial, max_wall_time=max_wall_time, stepper=stepper)

    def summarize(self, res):
        return summarize(res)

    def write(self, res, out, *, plots=True, meshcat=False):
        return write_outputs(res, out, plots=plots, meshcat=meshcat)

    def printed_keys(self, summary):
        if "rms_tracking_error_m" in summary:         # a reference: the error to x_d(t)
            return self.PRINTED_KEYS + self.TRACKING_KEYS
        return self.PRINTED_KEYS

    def show(self, sc):
        return show_position_text(sc, getattr(sc, "_robustness", None),
                                  getattr(sc, "_tune", None))

    def linearize(self, sc, path=None):
        try:
            return linearize_scenario(sc)
        except InputError as e:           # a number the linearisation overflows on
            raise InputError(f"{path}: {e}" if path else str(e)) from e

    def delay_margin_options(self, sc, path, scale_gains=None):
        return parse_scale_gains(scale_gains, sc) if scale_gains else None

    def delay_margin(self, sc, *, scale_gains=None, max_delay=None, simulate=True):
        return delay_margin_report(sc, scale_gains=scale_gains, max_delay=max_delay,
                                   simulate=simulate)

    def write_delay_margin(self, rep, folder):
        return write_delay_margin_report(rep, folder)

    def delay_margin_text(self, rep):
        ms = rep["max_stable_delay_s"]
        margin = ("unstable at zero delay" if ms is None else
                  f"max stable delay {1e3 * ms:.3f} ms"
                  + (" (scan limit)" if rep["margin"]["bounded_by_scan_limit"] else ""))
        lines = [f"{rep['scenario']}: {margin} (h = {1e3 * rep['sample_period_s']:g} ms); at "
                 f"the scenario's delay {1e3 * rep['scenario_delay_s']:g} ms: "
                 f"{'stable' if rep['stable_at_scenario_delay'] else 'unstable'}, spectral "
                 f"radius {rep['spectral_radius_at_scenario_delay']:.6f}"]
        for row in rep.get("curve", []):
            v = row["max_stable_delay_s"]
            lines.append(f"  {row['field']} x {row['scale']:g}: "
                         + ("—" if v is None else f"{1e3 * v:.3f} ms")
                         + (f" ({row['error']})" if row.get("error") else ""))
        return "\n".join(lines + _simulation_lines(rep))


class PathFollowingKind(ScenarioKind):
    """Chapter 3's path following (a top-level ``path:`` block)."""

    name = "path"
    scenario_type = PathScenario
    result_type = PathRunResult
    PRINTED_KEYS = ("status", "final_path_error_m", "final_speed_error_mps",
                    "final_yaw_error_rad", "max_tilt_deg", "max_abs_roll_deg",
                    "max_abs_pitch_deg", "max_abs_roll_pitch_second_half_deg",
                    "max_thrust_N", "bound_holds", "wall_time_s")

    def read(self, path):
        return load_path_scenario(path)

    def load(self, path, duration=None):
        sc = load_path_scenario(path)
        if duration is not None:
            try:
                validate_path_scenario(sc, duration=duration)
            except InputError as e:
                raise PathScenarioError(f"{path}: {e}") from e
        sc._law = build_law(sc, str(path))        # checked once, reused by the run
        return sc

    def describe(self, sc, duration):
        T = sc.simulation.duration if duration is None else duration
        return f"running path-following scenario {sc.name} for {T:g} s"

    def warnings(self, sc):
        w = bound_warning(sc, law=getattr(sc, "_law", None))
        return (w,) if w else ()

    def run(self, sc, *, duration=None, backend=None, max_wall_time=None, progress=None,
            partial=True, stepper=None):
        drake_stepper(stepper, "path-following scenarios")
        return run_path_scenario(sc, duration=duration, backend=backend, partial=partial,
                                 max_wall_time=max_wall_time, progress=progress,
                                 law=getattr(sc, "_law", None))

    def summarize(self, res):
        return summarize_path(res)

    def write(self, res, out, *, plots=True, meshcat=False):
        return write_path_outputs(res, out, plots=plots, meshcat=meshcat)

    def show(self, sc):
        return dump_path_scenario(sc)

    def not_for(self, verb, path):
        also = " (and formations)" if verb in FORMATION_VERBS else ""
        return InputError(f"{path}: is a path-following scenario (a top-level path: "
                          f"block); {verb} takes position-loop scenarios{also}")

    def linearize(self, sc, path=None):
        raise self.not_for("linearize", path)


class FormationKind(ScenarioKind):
    """N vehicles on a graph (a top-level ``vehicles:`` list or ``count`` + ``template``)."""

    name = "formation"
    scenario_type = FormationScenario
    result_type = FormationRunResult
    PRINTED_KEYS = ("status", "num_vehicles", "final_formation_error_m", "converged",
                    "settling_time_s", "min_separation_m", "min_separation_pair",
                    "min_separation_time_s", "max_tilt_deg", "wall_time_s")

    def read(self, path):
        return load_formation(path)

    def load(self, path, duration=None):
        sc = load_formation(path)
        try:
            sc._checked = validate_formation(sc, duration=duration)     # (graph, law)
        except InputError as e:
            raise FormationScenarioError(f"{path}: {e}") from e
        return sc

    def describe(self, sc, duration):
        T = sc.simulation.duration if duration is None else duration
        return (f"running formation {sc.name} ({len(sc.vehicles)} vehicles, "
                f"graph {sc.graph.kind}) for {T:g} s")

    def run(self, sc, *, duration=None, backend=None, max_wall_time=None, progress=None,
            partial=True, stepper=None):
        drake_stepper(stepper, "formations")
        graph, law = getattr(sc, "_checked", None) or validate_formation(sc,
                                                                         duration=duration)
        return run_formation(sc, duration=duration, backend=backend, partial=partial,
                             max_wall_time=max_wall_time, progress=progress,
                             graph=graph, law=law)

    def summarize(self, res):
        return summarize_formation(res)

    def write(self, res, out, *, plots=True, meshcat=False):
        return write_formation_outputs(res, out, plots=plots, meshcat=meshcat)

    def linearize(self, sc, path=None):
        return linearize_formation(sc)

    def linearize_text(self, rep):
        dev = rep["prediction_max_deviation"]
        return (f"{rep['scenario']}: {rep['verdict']} (spectral abscissa "
                f"{rep['spectral_abscissa']:.4g} 1/s, {len(rep['eigenvalues'])} tangent "
                f"eigenvalues of {rep['num_vehicles']} vehicles; the design prediction "
                "matches to " + ("—" if dev is None else f"{dev:.2e}") + ")")

    def delay_margin_options(self, sc, path, scale_gains=None):
        if sc.link_delay is None:
            raise InputError(f"{path}: link_delay: the formation has no link delay "
                             "(give link_delay: {period, delay})")
        if scale_gains:
            raise InputError("--scale-gains is not supported for formation files")
        return None

    def delay_margin(self, sc, *, scale_gains=None, max_delay=None, simulate=True):
        return delay_margin_formation(sc, max_delay=max_delay, simulate=simulate)

    def write_delay_margin(self, rep, folder):
        return write_delay_report(rep, folder)

    def delay_margin_text(self, rep):
        ms = rep["max_stable_delay_s"]
        line = (f"{rep['scenario']}: " + ("unstable at zero delay" if ms is None else
                                          f"max stable link delay {1e3 * ms:.3f} ms")
                + f" (h = {1e3 * rep['sample_period_s']:g} ms); at the file's delay "
                f"{1e3 * rep['scenario_delay_s']:g} ms: "
                f"{'stable' if rep['stable_at_scenario_delay'] else 'unstable'}, spectral "
                f"radius {rep['spectral_radius_at_scenario_delay']:.6f}")
        return "\n".join([line] + _simulation_lines(rep))


#: every kind, in the order a file is matched (the one dispatch table).
KINDS: Tuple[ScenarioKind, ...] = (FormationKind(), PathFollowingKind(), PositionLoopKind())
_BY_NAME = {k.name: k for k in KINDS}


def kind_of_file(path) -> ScenarioKind:
    """The kind of the scenario file ``path`` (None: the embedded default, a position
    loop).  A path that is not a readable file is left to the position loader, whose
    messages name what is wrong with it.  A vehicle file is refused, an InputError
    saying what it is and how a scenario uses it (the verbs check it before any output
    folder is made: :func:`se3drake.scenarios.library.scenario_file`)."""
    if path is None or not Path(path).is_file():
        return _BY_NAME["position"]
    check_not_vehicle_file(path)
    return _BY_NAME[scenario_kind(read_scenario_text(path))]


def kind_of(scenario) -> ScenarioKind:
    """The kind of a loaded scenario object."""
    for k in KINDS:
        if isinstance(scenario, k.scenario_type):
            return k
    raise TypeError(f"not a scenario: {type(scenario).__name__} (load one with "
                    "se3drake.load_scenario)")


def kind_named(name: str) -> ScenarioKind:
    return _BY_NAME[name]


def load_any(path, duration: Optional[float] = None):
    """Any kind of scenario file, loaded and validated: (kind, scenario).  ``path`` is a
    file, or a shipped scenario's name (:func:`se3drake.scenarios.library.resolve`)."""
    path = library.scenario_file(path)
    kind = kind_of_file(path)
    return kind, kind.load(path, duration=duration)
