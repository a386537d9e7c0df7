"""The ``tune:`` block of a scenario: what ``se3drake tune`` minimises, over which runs,
under which limits (:mod:`se3drake.studies.tune`).

Like ``robustness:``, the block is cut from the file before the scenario's schema reads
it (:func:`split_tune`), loaded by ``yaml_load_typed`` into :class:`TuneSpec` and checked
when the scenario loads (a bad weight is an input error naming ``tune.<field>``); only
``se3drake tune`` uses it.  The command line's ``--weights NAME=V,...`` and options
override it field by field (:func:`parse_weights`).

The cost of one run (every term an integral over the run, ``e = x - xbar`` the position
error, ``u1`` the thrust, ``tau`` the torque, ``m g`` the controller's hover thrust)::

    J = position * int |e|^2 dt + thrust * int (u1 - m g)^2 dt + torque * int |tau|^2 dt
        + settling * int t |e|^2 dt + overshoot * int max(0, e . v)^2 dt

averaged over the runs.  ``settling`` weights late errors more (a smooth stand-in for
the settling time, the ITSE criterion).  ``overshoot`` charges the rate at which the
distance to the target grows (``e . v = d(|e|^2/2)/dt``, zero while the vehicle
approaches): a response that passes the target and swings back pays, a monotone
approach does not (a smooth stand-in for the overshoot; C^1 in the state).
"""

import dataclasses
import math
from dataclasses import dataclass
from typing import Dict, Optional


from se3drake.core.errors import InputError
from se3drake.scenarios.robustness import parse_block, split_key
from se3drake.scenarios.validation import read_scenario_text


#: the cost's weights (:class:`TuneSpec` fields, ``--weights`` names).
WEIGHTS = ("position", "thrust", "torque", "settling", "overshoot")


@dataclass
class TuneSpec:
    """What ``se3drake tune`` minimises and how (module doc).

    Attributes:
        free: the gains tuned, ``stage.field`` (``translational.K1``,
            ``tracker.KR``; ``stage.field[i]`` one axis); None: every gain of the
            translational stage and the tracker (:func:`se3drake.studies.tune_gains.default_free`).
        position, thrust, torque, settling, overshoot: the cost's weights (module doc),
            >= 0, not all zero.
        samples: random initial attitudes (and positions, velocities, rates) of the
            Monte Carlo sampler the tuner runs besides the scenario's own initial state.
        held_out: more random samples, from another seed, the tuner never sees: the
            before/after comparison.
        seed: the samples' seed (the held-out ones use ``seed + 1``).
        robustness: also draw each sample's plant (mass, inertia, wind, drag) from the
            file's ``robustness:`` ranges.
        duration: simulated time of a run (s; None: the scenario's).
        iterations: the optimiser's major-iteration limit.
        max_evaluations: a limit on the cost's evaluations (each is every run; SNOPT's
            line searches take several per iteration); None: 3 x ``iterations`` + 2.
        bounds: every free gain stays within [lo, hi] times its initial value.
        max_thrust: thrust limit (N): the bound the law's saturations put on |T_d| must
            stay below it (None: no limit).
        max_torque: torque limit (N m): the largest torque over the tuning runs must stay
            below it (None: no limit).
        delay_margin_factor: with a ``sample_and_hold``, the largest stable delay must be
            at least this multiple of the hold's delay.
        min_thrust_fraction: the lowest thrust the translational law can ask for,
            ``m (g - M23)`` for (5.1), at least this fraction of ``m g`` (Section 5.1's
            ``M23 < g`` is the fraction 0; near it the attitude extraction divides by
            a thrust near zero).
        workers: processes that share the runs (1: in-process).
    """
    free: Optional[list[str]] = None
    position: float = 1.0
    thrust: float = 0.01
    torque: float = 0.001
    settling: float = 0.0
    overshoot: float = 0.0
    samples: int = 8
    held_out: int = 8
    seed: int = 0
    robustness: bool = False
    duration: Optional[float] = None
    iterations: int = 20
    max_evaluations: Optional[int] = None
    bounds: list[float] = dataclasses.field(default_factory=lambda: [0.2, 5.0])
    max_thrust: Optional[float] = None
    max_torque: Optional[float] = None
    delay_margin_factor: float = 2.0
    min_thrust_fraction: float = 0.1
    workers: int = 1

    def evaluation_limit(self) -> int:
        return (3 * self.iterations + 2) if self.max_evaluations is None \
            else self.max_evaluations

    def weights(self) -> Dict[str, float]:
        return {k: float(getattr(self, k)) for k in WEIGHTS}

    def check(self) -> "TuneSpec":
        """InputError naming ``tune.<field>`` and the value."""
        for k in WEIGHTS:
            _number(k, getattr(self, k), lo=0.0)
        if not any(getattr(self, k) > 0 for k in WEIGHTS):
            raise InputError(f"tune: every weight is 0 ({', '.join(WEIGHTS)}): "
                             "there is nothing to minimise")
        for k, lo in (("samples", 0), ("held_out", 0), ("iterations", 1), ("workers", 1)):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise InputError(f"tune.{k} must be an integer >= {lo}, got {v!r}")
        m = self.max_evaluations
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise InputError(f"tune.max_evaluations must be an integer >= 1, got {m!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"tune.seed must be an integer >= 0, got {self.seed!r}")
        if self.duration is not None:
            _number("duration", self.duration, lo=0.0, strict=True)
        b = self.bounds
        if not isinstance(b, (list, tuple)) or len(b) != 2:
            raise InputError(f"tune.bounds must be [lo, hi] factors, got {b!r}")
        lo = _number("bounds", b[0], lo=0.0, strict=True)
        hi = _number("bounds", b[1], lo=0.0, strict=True)
        if not lo <= 1.0 <= hi:
            raise InputError(f"tune.bounds must hold the initial gains (lo <= 1 <= hi), "
                             f"got {list(b)}")
        for k in ("max_thrust", "max_torque"):
            if getattr(self, k) is not None:
                _number(k, getattr(self, k), lo=0.0, strict=True)
        _number("delay_margin_factor", self.delay_margin_factor, lo=0.0)
        f = _number("min_thrust_fraction", self.min_thrust_fraction, lo=0.0)
        if not f < 1:
            raise InputError(f"tune.min_thrust_fraction must be < 1, got {f!r}")
        if self.free is not None:
            if not isinstance(self.free, list) or not self.free or \
                    not all(isinstance(n, str) and n for n in self.free):
                raise InputError(f"tune.free must be a list of gain names "
                                 f"(e.g. [translational.K1, tracker.KR]), got {self.free!r}")
        return self


def _number(name, v, lo=None, strict=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"tune.{name} must be a finite number, got {v!r}")
    if lo is not None and (v <= lo if strict else v < lo):
        raise InputError(f"tune.{name} must be {'>' if strict else '>='} {lo:g}, got {v!r}")
    return float(v)


def split_tune(text: str, where: str = "<yaml string>"):
    """(the scenario text without its top-level ``tune:`` key, that key's lines or None)."""
    return split_key(text, "tune", where)


def parse_tune(snippet: Optional[str], where: str = "<yaml string>") -> TuneSpec:
    """The :class:`TuneSpec` of a ``tune:`` block (None or empty: the defaults), checked;
    InputError naming the file and ``tune.<field>``."""
    spec = parse_block(snippet, "tune", TuneSpec, where)
    try:
        return spec.check()
    except InputError as e:
        raise InputError(f"{where}: {e}") from e


def read_tune(path) -> TuneSpec:
    """The :class:`TuneSpec` of a scenario file's ``tune:`` block (the defaults when it
    has none)."""
    text = read_scenario_text(path)
    return parse_tune(split_tune(text, str(path))[1], str(path))


def parse_weights(text: Optional[str], spec: TuneSpec) -> TuneSpec:
    """``--weights position=1,thrust=0.01`` over ``spec`` (a checked copy)."""
    if not text:
        return spec
    changes = {}
    for item in str(text).split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in WEIGHTS:
            raise InputError(f"--weights {text!r}: write NAME=V,... with NAME one of "
                             f"{', '.join(WEIGHTS)} (got {item!r})")
        try:
            changes[name] = float(value)
        except ValueError:
            raise InputError(f"--weights {text!r}: {name} must be a number, "
                             f"got {value!r}") from None
    try:
        return dataclasses.replace(spec, **changes).check()
    except InputError as e:
        raise InputError(f"--weights {text!r}: {e}") from e
