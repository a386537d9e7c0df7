"""The free gains of ``se3drake tune``: their names, their values in a scenario, the
map from them to a compiled loop's parameter slots (with its Jacobian), and the laws'
own conditions on them as linear inequalities.

Names
    ``translational.F`` is every axis of the translational law's per-axis field ``F``
    (its ``RUNTIME_FIELDS``: (5.1)'s ``M1, M2, K1, K2``, the saturated PD's ``kx, kv,
    M``, the integral law's ``KI, MI`` too), ``translational.F[j]`` axis j;
    ``tracker.KR``, ``tracker.KOmega`` ((5.3), Lee's tracker is not a run-time
    parameter of the compiled loop and is refused), ``tracker.KQ`` (the quaternion
    PD), ``tracker.a[i]`` (the weights of (5.3), not in the default set: they scale
    with K_R, ``K = K_R diag(A - a_i)``, so K_R and a together are redundant).

The slot map
    The loop is compiled once for a *generic* copy of the scenario (every free entry
    times a distinct factor near 1, so no free entry is 0 or 1 and no two are equal:
    each is its own slot, :mod:`se3drake.run.compiled_params`).  For a gains vector g,
    :meth:`GainMap.values` computes the tuned blocks' run-time parameters for g as the
    blocks compute them, without building one (``se3drake.run.simulate.parameter_values``,
    0.2-0.3 ms; building the float loop took 2.4-6 ms), and :meth:`GainMap.write` puts
    them into those slots: the derived ones (``translational.law.K1_over_K2``, computed
    by the law as the loop computes it) included.  The Jacobian d slots / d g is the central difference of
    that purely algebraic map with ``h = 1e-7 max(1, |g_i|)`` (the map is rational in
    g, so its truncation error is O(h^2) and its rounding error about 1e-9 relative;
    the identity entries come out exact to that).

The conditions (:func:`law_conditions`), each ``a . g <= b`` over the free gains with
the fixed ones folded into b, strict ones with a margin of 1e-4 relative:
Section 5.1's ``M1j < M2j / 2``, ``M23 < g`` and every level and gain > 0; the integral
law's ``0 < MIj < M1j``, ``KIj > 0``; the saturated PD's ``M3 < g``; the trackers'
gains > 0 and (5.3)'s weights distinct (their initial order kept).  Positivity is in
the bounds (a factor > 0 of the initial value).  The final check is the laws' own
``check()`` on the tuned scenario (:func:`se3drake.scenarios.tracking.validate`).
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from se3drake.core.errors import InputError
from se3drake.run.simulate import parameter_values
from se3drake.scenarios.tracking import Scenario, controller_value

#: the tracker gains the default set tunes, by law (its run-time parameters).
TRACKER_GAINS = {"ModifiedTrace": ("KR", "KOmega"), "QuaternionPD": ("KQ", "KOmega")}
#: tracker fields that may be named but are not in the default set.
TRACKER_OPTIONAL = {"ModifiedTrace": ("a",)}
#: strict inequalities hold with this relative margin (SNOPT keeps linear constraints
#: to 1e-6; the Jacobian's differences step 1e-7 relative).
MARGIN = 1e-4
#: the generic copy's factors: entry k of the free gains times 1 + GENERIC * (k + 1).
GENERIC = 1e-3

_NAME = re.compile(r"^(?P<stage>translational|tracker)\.(?P<field>[A-Za-z_0-9]+)"
                   r"(\[(?P<i>\d+)\])?$")


@dataclass(frozen=True)
class Gain:
    """One scalar gain: ``stage`` (translational or tracker), ``field``, ``index``
    (the entry of a list field, None for a scalar)."""
    stage: str
    field: str
    index: Optional[int] = None

    @property
    def name(self) -> str:
        return f"{self.stage}.{self.field}" + ("" if self.index is None else f"[{self.index}]")


def _fields(scenario: Scenario, stage: str, optional: bool) -> Tuple[str, ...]:
    law = getattr(scenario, stage)
    kind = type(law).__name__
    if stage == "translational":
        return tuple(getattr(law, "RUNTIME_FIELDS", ()))
    return TRACKER_GAINS.get(kind, ()) + (TRACKER_OPTIONAL.get(kind, ()) if optional else ())


def _expand(scenario: Scenario, stage: str, field: str) -> List[Gain]:
    v = getattr(getattr(scenario, stage), field)
    if isinstance(v, (list, tuple, np.ndarray)):
        return [Gain(stage, field, j) for j in range(len(v))]
    return [Gain(stage, field)]


def default_free(scenario: Scenario) -> List[str]:
    """Every gain of the translational stage and the tracker (module doc)."""
    return [f"{st}.{f}" for st in ("translational", "tracker")
            for f in _fields(scenario, st, False)]


def free_gains(scenario: Scenario, names: Optional[Sequence[str]] = None) -> List[Gain]:
    """The scalar gains named (None: :func:`default_free`), in order, each once;
    InputError naming an unknown one and the names this scenario's laws have."""
    names = default_free(scenario) if names is None else list(names)
    known = [f"{st}.{f}" for st in ("translational", "tracker")
             for f in _fields(scenario, st, True)]
    out: List[Gain] = []
    for name in names:
        m = _NAME.match(str(name).strip())
        if m is None or f"{m.group('stage')}.{m.group('field')}" not in known:
            why = ""
            if m is not None and m.group("stage") == "tracker" and \
                    type(scenario.tracker).__name__ not in TRACKER_GAINS:
                why = (f" (the tracker !{type(scenario.tracker).__name__}'s gains are not "
                       "run-time parameters of the compiled loop)")
            raise InputError(f"--free {name!r}: not a gain of this scenario{why}; its gains "
                             f"are {', '.join(known) or 'none'} (stage.field or "
                             "stage.field[i])")
        gains = _expand(scenario, m.group("stage"), m.group("field"))
        if m.group("i") is not None:
            i = int(m.group("i"))
            if gains[0].index is None or i >= len(gains):
                raise InputError(f"--free {name!r}: {m.group('stage')}.{m.group('field')} "
                                 f"has no entry {i}")
            gains = [gains[i]]
        out.extend(g for g in gains if g not in out)
    if not out:
        raise InputError("--free: no gain to tune")
    return out


def gain_values(scenario: Scenario, gains: Sequence[Gain]) -> np.ndarray:
    """The gains' values in ``scenario``."""
    out = []
    for g in gains:
        v = getattr(getattr(scenario, g.stage), g.field)
        out.append(float(v if g.index is None else v[g.index]))
    return np.array(out)


def with_gains(scenario: Scenario, gains: Sequence[Gain], values) -> Scenario:
    """A copy of ``scenario`` with the gains set to ``values`` (floats, lists kept lists)."""
    sc = copy.deepcopy(scenario)
    for g, x in zip(gains, np.asarray(values, dtype=float)):
        law = getattr(sc, g.stage)
        if g.index is None:
            setattr(law, g.field, float(x))
        else:
            v = [float(a) for a in getattr(law, g.field)]
            v[g.index] = float(x)
            setattr(law, g.field, v)
    return sc


def generic(scenario: Scenario, gains: Sequence[Gain]) -> Scenario:
    """The generic copy (module doc) the loop is compiled for."""
    g0 = gain_values(scenario, gains)
    return with_gains(scenario, gains, g0 * (1.0 + GENERIC * np.arange(1, len(g0) + 1)))


class GainMap:
    """Gains -> the run-time parameters of the tuned blocks (module doc), by the
    parameter's full name (``translational.law.K1``, ``tracker.stabilizer.KR``, the
    derived ``translational.law.K1_over_K2``), for any compiled loop holding those
    blocks (:meth:`write`).  ``base``: the scenario whose blocks are rebuilt."""

    def __init__(self, base: Scenario, gains: Sequence[Gain]):
        self.base, self.gains = base, list(gains)
        self.stages = sorted({g.stage for g in self.gains})

    def values(self, g) -> Dict[str, np.ndarray]:
        """{full name: flat float array} of the tuned blocks' run-time parameters for the
        gains ``g``, computed as the blocks compute them but without building one
        (:func:`se3drake.run.simulate.parameter_values`; ValueError when a law refuses
        them)."""
        sc = with_gains(self.base, self.gains, g)
        return {k: np.asarray(v, dtype=float).reshape(-1)
                for k, v in parameter_values(sc).items() if k.split(".")[0] in self.stages}

    def jacobian(self, g) -> Dict[str, np.ndarray]:
        """{full name: d flat / d g (size, len(g))} (module doc)."""
        g = np.asarray(g, dtype=float)
        cols = []
        for i in range(len(g)):
            h = 1e-7 * max(1.0, abs(g[i]))
            up, dn = g.copy(), g.copy()
            up[i] += h
            dn[i] -= h
            a, b = self.values(up), self.values(dn)
            cols.append({k: (a[k] - b[k]) / (2 * h) for k in a})
        return {k: np.stack([c[k] for c in cols], axis=1) for k in cols[0]} if cols else {}

    @staticmethod
    def rows(plan, names) -> List[dict]:
        """The layout rows of ``plan`` whose full names are in ``names``."""
        sn = plan["system_names"]
        return [p for p in plan.get("parameters", ())
                if f"{sn[p['block']]}.{p['name']}" in names]

    @staticmethod
    def write(plan, vector, values, jacobian=None):
        """(a copy of ``vector`` with the slots of ``values`` set, d slots / d g or
        None): each slot takes its group's first entry (no structure check: the loop
        is compiled for the generic copy, where every free entry is its own slot)."""
        out = np.array(vector, dtype=float)
        n = None if jacobian is None else next(iter(jacobian.values())).shape[1]
        J = None if jacobian is None else np.zeros((len(out), n))
        sn = plan["system_names"]
        for p in GainMap.rows(plan, values):
            name = f"{sn[p['block']]}.{p['name']}"
            for j, group in enumerate(p["groups"]):
                out[p["offset"] + j] = values[name][group[0]]
                if J is not None:
                    J[p["offset"] + j] = jacobian[name][group[0]]
        return out, J


# --------------------------------------------------------------------------
# The laws' conditions as linear inequalities
# --------------------------------------------------------------------------
@dataclass
class Condition:
    """``sum coeffs[gain] * gain <= bound`` (``text``: the condition, as the law states it)."""
    coeffs: Dict[Gain, float]
    bound: float
    text: str


def _axes(law, field):
    return [Gain(law, field, j) for j in range(3)]


def law_conditions(scenario: Scenario, min_thrust_fraction: float = 0.0) -> List[Condition]:
    """Every condition of the scenario's translational law and tracker that is linear
    in the gains (module doc), over all their gains (free or not); the vertical level
    below ``(1 - min_thrust_fraction) g`` (0: the theorem's ``M23 < g``)."""
    out: List[Condition] = []
    law = scenario.translational
    kind = type(law).__name__
    g = min(float(scenario.vehicle.gravity), float(controller_value(scenario, "gravity")))
    if kind in ("NestedSaturation", "IntegralNestedSaturation"):
        for j in range(3):
            m1, m2 = Gain("translational", "M1", j), Gain("translational", "M2", j)
            out.append(Condition({m1: 1.0, m2: -0.5}, -MARGIN,
                                 f"M1{j + 1} < M2{j + 1}/2 (Section 5.1)"))
        out.append(Condition({Gain("translational", "M2", 2): 1.0},
                             g * (1 - max(MARGIN, min_thrust_fraction)),
                             f"M23 < g = {g:g} (Section 5.1)" if not min_thrust_fraction else
                             f"M23 <= (1 - {min_thrust_fraction:g}) g = "
                             f"{(1 - min_thrust_fraction) * g:g} (Section 5.1's M23 < g, "
                             "with tune.min_thrust_fraction)"))
    if kind == "IntegralNestedSaturation":
        for j in range(3):
            out.append(Condition({Gain("translational", "MI", j): 1.0,
                                  Gain("translational", "M1", j): -1.0}, -MARGIN,
                                 f"MI{j + 1} < M1{j + 1} (the integral's authority)"))
    if kind == "SaturatedPD":
        out.append(Condition({Gain("translational", "M", 2): 1.0},
                             g * (1 - max(MARGIN, min_thrust_fraction)),
                             f"M3 <= (1 - {min_thrust_fraction:g}) g (M3 < g)"))
    tr = scenario.tracker
    if type(tr).__name__ == "ModifiedTrace":
        a = np.asarray(tr.a, dtype=float)
        order = np.argsort(a)
        for lo, hi in zip(order[:-1], order[1:]):
            out.append(Condition({Gain("tracker", "a", int(lo)): 1.0,
                                  Gain("tracker", "a", int(hi)): -1.0}, -MARGIN,
                                 f"a{lo + 1} < a{hi + 1} ((5.3): distinct weights)"))
    return out


def linear_constraints(scenario: Scenario, gains: Sequence[Gain],
                       min_thrust_fraction: float = 0.0
                       ) -> Tuple[np.ndarray, np.ndarray, List[str]]:
    """(A, b, texts): the conditions that involve a free gain as ``A g <= b`` over the
    free gains (the fixed ones folded into b)."""
    index = {g: i for i, g in enumerate(gains)}
    rows, bounds, texts = [], [], []
    for c in law_conditions(scenario, min_thrust_fraction):
        if not any(k in index for k in c.coeffs):
            continue
        a = np.zeros(len(gains))
        b = c.bound
        for k, w in c.coeffs.items():
            if k in index:
                a[index[k]] += w
            else:
                b -= w * gain_values(scenario, [k])[0]
        rows.append(a)
        bounds.append(b)
        texts.append(c.text)
    return (np.array(rows).reshape(-1, len(gains)), np.array(bounds), texts)


def thrust_bound(scenario: Scenario) -> Optional[float]:
    """The bound the translational law's outer saturation puts on |T_d| (N), with the
    controller's mass and gravity: ``m sqrt(M21^2 + M22^2 + (g + M23)^2)`` for (5.1) and
    its integral form, the same with ``M`` for the saturated PD; None for another law."""
    law = scenario.translational
    M = getattr(law, "M2", getattr(law, "M", None))
    if M is None:
        return None
    m = float(controller_value(scenario, "mass"))
    g = float(controller_value(scenario, "gravity"))
    M = np.asarray(M, dtype=float)
    return float(m * np.sqrt(M[0] ** 2 + M[1] ** 2 + (g + M[2]) ** 2))
