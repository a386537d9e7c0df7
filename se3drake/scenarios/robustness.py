"""The ``robustness:`` block of a scenario: the varied parameters, their units and ranges,
the spec's own range checks and the --vary overrides.
"""

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Tuple

import numpy as np
import yaml

from se3drake.core.errors import InputError


if TYPE_CHECKING:
    from se3drake.scenarios.tracking import Scenario
from se3drake.scenarios.common import locate_schema_error


#: The parameters a study can vary, in the order they are drawn.
PARAMETERS = ("mass_scale", "inertia_scale", "wind_speed", "wind_direction_deg",
              "turbulence", "rotor_drag_scale", "gyro_bias")


#: Units of the parameters (for the reports).
UNITS = {"mass_scale": "–", "inertia_scale": "–", "wind_speed": "m/s",
         "wind_direction_deg": "deg", "turbulence": "m/s", "rotor_drag_scale": "–",
         "gyro_bias": "rad/s"}


#: Rotor drag (N s/m per body axis) when the scenario has no drag.
DEFAULT_ROTOR_DRAG = [0.3, 0.3, 0.0]


# --------------------------------------------------------------------------
# The ranges
# --------------------------------------------------------------------------
@dataclass
class RobustnessSpec:
    """Uniform ranges of the varied parameters (module doc); None: not varied.

    Attributes:
        mass_scale: [lo, hi] of the plant's mass (and actuator masses) over the nominal.
        inertia_scale: [lo, hi] of the plant's inertia over the nominal.
        wind_speed: [lo, hi] m/s of a constant horizontal wind (``!ConstantWind``).
        wind_direction_deg: [lo, hi] azimuth (deg) the wind blows toward, from x to y.
        turbulence: [lo, hi] m/s, the mean speed W20 of a ``!DrydenWind`` (excludes
            ``wind_speed``).
        rotor_drag_scale: [lo, hi] factor on the drag's ``rotor_drag``.
        gyro_bias: [lo, hi] rad/s, each body axis of ``sensors.gyro_bias``.
        tolerance_m: a converged sample ends within this distance of the target (m).
        settle_by_s: if set, a converged sample also stays within ``tolerance_m``
            from this time on (s).
        rotor_drag: (d_x, d_y, d_z) N s/m, the drag used when the scenario has none.
        altitude: the Dryden wind's altitude (m).
    """
    mass_scale: Optional[list[float]] = None
    inertia_scale: Optional[list[float]] = None
    wind_speed: Optional[list[float]] = None
    wind_direction_deg: Optional[list[float]] = None
    turbulence: Optional[list[float]] = None
    rotor_drag_scale: Optional[list[float]] = None
    gyro_bias: Optional[list[float]] = None
    tolerance_m: float = 0.5
    settle_by_s: Optional[float] = None
    rotor_drag: list[float] = field(default_factory=lambda: list(DEFAULT_ROTOR_DRAG))
    altitude: float = 10.0

    def varied(self) -> Dict[str, List[float]]:
        """{name: [lo, hi]} of the parameters given, in :data:`PARAMETERS` order."""
        return {n: [float(a) for a in getattr(self, n)] for n in PARAMETERS
                if getattr(self, n) is not None}

    def check(self, scenario: Optional["Scenario"] = None, duration: Optional[float] = None):
        """InputError naming the field (``robustness.<name>``) and the value; with a
        scenario, also what the ranges need of it (an estimator for ``gyro_bias``)
        and that the scenario is valid at both ends of every range."""
        for name in PARAMETERS:
            r = getattr(self, name)
            if r is None:
                continue
            lo, hi = _range(name, r)
            if name in ("mass_scale", "inertia_scale", "rotor_drag_scale"):
                if not lo > 0:
                    raise InputError(f"robustness.{name} must be > 0 (a scale factor), "
                                     f"got {list(r)}")
            if name in ("wind_speed", "turbulence") and lo < 0:
                raise InputError(f"robustness.{name} must be >= 0 (m/s), got {list(r)}")
        if self.wind_speed is not None and self.turbulence is not None:
            raise InputError("robustness: give wind_speed (a constant wind) or turbulence "
                             "(a Dryden wind of that mean speed), not both")
        if self.wind_direction_deg is not None and self.wind_speed is None \
                and self.turbulence is None:
            raise InputError("robustness.wind_direction_deg is given but neither wind_speed "
                             "nor turbulence: there is no wind to turn")
        t = self.tolerance_m
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) \
                or not t > 0:
            raise InputError(f"robustness.tolerance_m must be a finite number > 0 (m), "
                             f"got {t!r}")
        s = self.settle_by_s
        if s is not None:
            if isinstance(s, bool) or not isinstance(s, (int, float)) or \
                    not math.isfinite(s) or s < 0:
                raise InputError(f"robustness.settle_by_s must be a finite number >= 0 (s), "
                                 f"got {s!r}")
            if duration is not None and s > duration:
                raise InputError(f"robustness.settle_by_s = {s:g} s is after the end of the "
                                 f"run ({duration:g} s)")
        try:
            d = np.asarray(self.rotor_drag, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            d = np.array([np.nan])
        if d.size != 3 or not np.all(np.isfinite(d)) or np.any(d < 0):
            raise InputError(f"robustness.rotor_drag must be 3 finite numbers >= 0 (N s/m), "
                             f"got {self.rotor_drag!r}")
        a = self.altitude
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a) \
                or not a > 0:
            raise InputError(f"robustness.altitude must be a finite number > 0 (m), got {a!r}")
        if scenario is not None:
            self._check_against(scenario, duration)
        return self

    def _check_against(self, scenario: "Scenario", duration):
        if self.gyro_bias is not None and scenario.estimator is None:
            raise InputError("robustness.gyro_bias needs an estimator: the scenario's stages "
                             "read the true state, so a gyro bias would be ignored (add "
                             "'estimator:' and 'sensors:' to the scenario)")
        if scenario.reference is not None:
            raise InputError("robustness: the scenario tracks a reference; the study "
                             "measures regulation to target_position (remove 'reference:')")

    def draw(self, rng) -> Dict[str, Any]:
        """One sample's parameters from ``rng`` (in :data:`PARAMETERS` order)."""
        p: Dict[str, Any] = {}
        for name, (lo, hi) in self.varied().items():
            if name == "gyro_bias":
                p[name] = [float(x) for x in rng.uniform(lo, hi, 3)]
            else:
                p[name] = float(rng.uniform(lo, hi))
        if "turbulence" in p:
            p["turbulence_seed"] = int(rng.integers(0, 2 ** 31 - 1))
        return p


def _short(v):
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:g}" for x in v) + "]"
    return f"{v:g}"


def _range(name, r):
    """(lo, hi) of a range, or InputError naming ``robustness.<name>``."""
    try:
        a = [float(x) for x in r]
    except (TypeError, ValueError):
        raise InputError(f"robustness.{name} must be a range [lo, hi] of two numbers, got "
                         f"{r!r}") from None
    if len(a) != 2 or not all(math.isfinite(x) for x in a):
        raise InputError(f"robustness.{name} must be a range [lo, hi] of two finite numbers, "
                         f"got {list(r)!r}")
    if a[0] > a[1]:
        raise InputError(f"robustness.{name} must have lo <= hi, got [{a[0]:g}, {a[1]:g}]")
    return a[0], a[1]


# --------------------------------------------------------------------------
# The scenario file: strip robustness:, parse it
# --------------------------------------------------------------------------
def split_robustness(text: str, where: str = "<yaml string>") -> Tuple[str, Optional[str]]:
    """(the scenario text without its top-level ``robustness:`` key, that key's lines
    or None).  The lines are cut from the text (tags and comments elsewhere kept)."""
    return split_key(text, "robustness", where)


def split_key(text: str, key: str, where: str = "<yaml string>") -> Tuple[str, Optional[str]]:
    """(the text without its top-level ``key:`` block, that block's lines or None): a
    block the scenario's schema does not hold (``robustness:``, ``tune:``)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise InputError(f"{where}: not valid YAML{at}: "
                         f"{getattr(e, 'problem', None) or str(e).splitlines()[0]}") from e
    if not isinstance(root, yaml.MappingNode):
        return text, None
    found = [(k, v) for k, v in root.value
             if isinstance(k, yaml.ScalarNode) and k.value == key]
    if not found:
        return text, None
    if len(found) > 1:
        raise InputError(f"{where}: the key '{key}' is given twice")
    k, v = found[0]
    if k.start_mark.column != 0:
        raise InputError(f"{where}: write '{key}:' as a block at the start of a line "
                         "(a top-level key)")
    lines = text.splitlines(keepends=True)
    start = k.start_mark.line
    end = v.end_mark.line + (1 if v.end_mark.column > 0 else 0)
    end = max(end, start + 1)
    snippet = "".join(lines[start:end])
    rest = "".join(lines[:start] + lines[end:])
    return rest, snippet


def parse_block(snippet: Optional[str], key: str, schema, where: str = "<yaml string>"):
    """The ``schema`` dataclass of a top-level ``key:`` block cut by :func:`split_key`
    (None or empty: the schema's defaults), loaded by ``yaml_load_typed``; InputError
    naming the file and ``key.<field>``."""
    from pydrake.common.yaml import yaml_load_typed

    if snippet is None:
        return schema()
    body = (yaml.safe_load(snippet) or {}).get(key)
    if body is None:
        return schema()
    if not isinstance(body, dict):
        raise InputError(f"{where}: {key}: expected a mapping of {schema.__name__} fields "
                         f"({', '.join(f.name for f in dataclasses.fields(schema))}), "
                         f"got {body!r}")
    try:
        return yaml_load_typed(schema=schema, data=snippet, child_name=key,
                               defaults=schema())
    except Exception as e:  # noqa: BLE001 - yaml_load_typed raises RuntimeError/ValueError
        located = locate_schema_error(yaml.safe_dump(body), schema)
        msg = f"{key}.{located}" if located else \
            f"{key}: " + (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise InputError(f"{where}: {msg}") from e


def parse_spec(snippet: Optional[str], where: str = "<yaml string>") -> RobustnessSpec:
    """The :class:`RobustnessSpec` of a ``robustness:`` block (None or empty: the
    defaults, nothing varied); InputError naming the key."""
    return parse_block(snippet, "robustness", RobustnessSpec, where)


def parse_vary(items) -> Dict[str, Optional[List[float]]]:
    """``--vary NAME=LO,HI`` / ``NAME=V`` / ``NAME=off`` options as {name: range or None}."""
    out: Dict[str, Optional[List[float]]] = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"--vary {item!r}: write NAME=LO,HI (e.g. mass_scale=0.8,1.2)")
        if name not in PARAMETERS:
            raise InputError(f"--vary {item!r}: unknown parameter {name!r} (choose one of "
                             f"{', '.join(PARAMETERS)})")
        if value.strip().lower() in ("off", "none"):
            out[name] = None
            continue
        try:
            nums = [float(x) for x in value.split(",")]
        except ValueError:
            raise InputError(f"--vary {item!r}: the range must be numbers LO,HI") from None
        if len(nums) == 1:
            nums = nums * 2
        if len(nums) != 2:
            raise InputError(f"--vary {item!r}: give two numbers LO,HI (or one value)")
        try:
            _range(name, nums)
        except InputError as e:
            raise InputError(f"--vary {item!r}: {str(e).replace('robustness.', '', 1)}") \
                from None
        out[name] = nums
    return out


def with_overrides(spec: RobustnessSpec, vary=None, tolerance=None, settle_by=None
                   ) -> RobustnessSpec:
    """``spec`` with the command line's ``--vary``, ``--tolerance`` and ``--settle-by``."""
    s = copy.deepcopy(spec)
    for name, r in parse_vary(vary).items():
        setattr(s, name, r)
    if tolerance is not None:
        if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
                and tolerance > 0):
            raise InputError(f"--tolerance must be a finite number > 0 (m), got {tolerance!r}")
        s.tolerance_m = float(tolerance)
    if settle_by is not None:
        if not (isinstance(settle_by, (int, float)) and math.isfinite(settle_by)
                and settle_by >= 0):
            raise InputError(f"--settle-by must be a finite number >= 0 (s), got {settle_by!r}")
        s.settle_by_s = float(settle_by)
    return s
