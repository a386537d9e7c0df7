"""The shipped position-loop scenarios, grouped by the structure of their loop.

Two files have the same *structure* when they name the same blocks (the types of every
stage, plant, actuator, estimator, sensor, reference, wind, drag...) with the same
switches (every boolean and string setting, e.g. a quasi-steady rotor model or a
quaternion law's sign): they differ only in numbers (gains, masses, initial states).  A
test of how a new block plugs into every loop needs one file of each structure, not
every file: the generated program of two files of one structure differs only in its
constants.
"""

from __future__ import annotations

import dataclasses
import glob
from pathlib import Path
from typing import Dict, List

ROOT = Path(__file__).resolve().parents[1]

#: the fields that hold no block: names, the initial state, the run settings.
_NOT_BLOCKS = ("name", "description", "initial", "simulation")


def _shape(value):
    """The block types and switches of ``value``, numbers left out."""
    if dataclasses.is_dataclass(value):
        return (type(value).__name__,) + tuple(
            (f.name, _shape(getattr(value, f.name))) for f in dataclasses.fields(value))
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, (list, tuple)) and any(dataclasses.is_dataclass(v) for v in value):
        return tuple(_shape(v) for v in value)
    return "number"


def structure(scenario) -> tuple:
    """The structure of a loaded position-loop scenario (see the module)."""
    return tuple((f.name, _shape(getattr(scenario, f.name)))
                 for f in dataclasses.fields(scenario) if f.name not in _NOT_BLOCKS)


def shipped_position_loops() -> List[str]:
    """Every shipped position-loop scenario file (sorted)."""
    from se3drake.scenarios.kinds import is_formation_file, is_path_scenario_text
    from se3drake.scenarios.vehicles import is_vehicle_file
    files = sorted(glob.glob(str(ROOT / "diagrams/**/*.yaml"), recursive=True))
    return [f for f in files if not is_vehicle_file(f) and not is_formation_file(f)
            and not is_path_scenario_text(Path(f).read_text())]


def one_of_each_structure() -> List[str]:
    """The first shipped position-loop file of each structure (sorted)."""
    from se3drake.scenarios.tracking import load_scenario
    seen: Dict[tuple, str] = {}
    for f in shipped_position_loops():
        seen.setdefault(structure(load_scenario(f)), f)
    return sorted(seen.values())
