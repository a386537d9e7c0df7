"""A loop's run-time parameters computed from its scenario without building a block
(se3drake.run.simulate.parameter_values) are the values the built blocks hold, bit for
bit: the numbers a retargeted compiled loop computes with (SampleRunner.retarget) are
those of a loop built for the sample.
"""

import glob
from pathlib import Path

import numpy as np
import pytest

from se3drake.run.compiled_params import (
    ParameterError,
    block_parameters,
    parameter_vector,
    parameter_vector_of,
)
from se3drake.run.simulate import build, parameter_values
from se3drake.scenarios.kinds import is_formation_file, is_path_scenario_text
from se3drake.scenarios.robustness import RobustnessSpec, with_overrides
from se3drake.scenarios.tracking import load_scenario
from se3drake.scenarios.vehicles import is_vehicle_file
from se3drake.run import simulate
from se3drake.studies.montecarlo_runner import SampleRunner
from se3drake.studies.robustness import RobustnessSetup, in_place_runner

ROOT = Path(__file__).resolve().parents[1]
POSITION_LOOPS = sorted(
    f for f in glob.glob(str(ROOT / "diagrams" / "**" / "*.yaml"), recursive=True)
    if not (is_vehicle_file(f) or is_formation_file(f)
            or is_path_scenario_text(Path(f).read_text())))
FIG5_2 = ROOT / "diagrams" / "thesis" / "fig5_2_rotation_upside_down.yaml"


def _built(sc):
    """{"block.name": value} read from the blocks of the built loop."""
    diagram = build(sc, log="state").diagram
    return {f"{s.get_name()}.{k}": v for s in diagram.GetSystems()
            for k, v in block_parameters(s).items()}


def _same_bits(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype == np.float64 and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), (k, a[k], b[k])


@pytest.mark.parametrize("path", POSITION_LOOPS, ids=lambda p: Path(p).stem)
def test_every_shipped_loop_s_parameters_without_blocks_are_its_blocks_values(path):
    sc = load_scenario(path)
    _same_bits(parameter_values(sc), _built(sc))


#: robustness samples that add or change every kind of run-time parameter a sweep moves:
#: the plant, the controller's nominal model, a constant wind with rotor drag, a still
#: and a turbulent Dryden wind, a gyro bias.
SAMPLES = [
    ("thesis/fig5_2_rotation_upside_down", {"mass_scale": 1.137, "inertia_scale": 0.871}),
    ("thesis/fig5_5_quaternion_upright", {"mass_scale": 0.83, "inertia_scale": 1.19}),
    ("thesis/fig5_2_rotation_upside_down",
     {"wind_speed": 2.3, "wind_direction_deg": 37.0, "rotor_drag_scale": 1.3}),
    ("vehicles/hover_crazyflie", {"mass_scale": 1.1, "wind_speed": 1.7,
                                  "rotor_drag_scale": 0.7}),
    ("design/crazyflie_wind_integral", {"mass_scale": 0.95, "inertia_scale": 1.05}),
    ("vehicles/hover_hummingbird", {"turbulence": 0.0, "turbulence_seed": 3}),
    ("vehicles/hover_hummingbird", {"turbulence": 2.5, "turbulence_seed": 3}),
    ("thesis/fig5_7_filter_upright", {"gyro_bias": [0.011, -0.02, 0.003],
                                      "mass_scale": 1.05}),
    ("thesis/fig6_3_coaxial_hil", {"mass_scale": 1.08, "inertia_scale": 0.93}),
]


@pytest.mark.parametrize("name, p", SAMPLES, ids=[f"{n.split('/')[-1]}-{'-'.join(p)}"
                                                  for n, p in SAMPLES])
def test_a_robustness_sample_s_parameters_without_blocks_are_its_blocks_values(name, p):
    base = load_scenario(ROOT / "diagrams" / f"{name}.yaml")
    setup = RobustnessSetup(RobustnessSpec(), base, 1.0)
    sc = setup.scenario(base, {"parameters": p})
    values = parameter_values(sc)
    _same_bits(values, _built(sc))
    if "mass_scale" in p:       # the plant moved, the controller's model stayed nominal
        assert values["plant.mass"] == pytest.approx(base.vehicle.mass * p["mass_scale"])
        assert values["translational.mass"] == float(base.vehicle.mass)


def test_the_parameter_vector_from_values_is_the_one_read_from_the_blocks():
    runner = SampleRunner(load_scenario(FIG5_2), duration=0.1)
    plan = runner.loop.plan
    setup = RobustnessSetup(RobustnessSpec(), runner.scenario, 0.1)
    sc = setup.scenario(runner.scenario, {"parameters": {"mass_scale": 1.2,
                                                         "inertia_scale": 0.8}})
    values = parameter_values(sc)
    systems = list(build(sc, log="state").diagram.GetSystems())
    assert parameter_vector_of(plan, values).tobytes() == \
        parameter_vector(plan, systems).tobytes()
    # every slot must be given: a missing one is an error, not the old value kept
    with pytest.raises(ParameterError, match="plant.inertia_inv"):
        parameter_vector_of(plan, {k: v for k, v in values.items()
                                   if k != "plant.inertia_inv"})
    # an entry the code holds as a constant (J's zero off-diagonal) is structure
    bent = dict(values, **{"plant.inertia": values["plant.inertia"] + 0.01})
    with pytest.raises(ParameterError, match="constant"):
        parameter_vector_of(plan, bent)


def test_a_retargeted_runner_builds_nothing_and_runs_the_sample_of_its_own_runner(
        monkeypatch):
    """The sample of a retargeted runner equals the one of a runner built for it, bit for
    bit, and the retarget builds no diagram (whence no leak, no pool recycling)."""
    spec = with_overrides(RobustnessSpec(), ["mass_scale=0.8,1.2", "inertia_scale=0.8,1.2"])
    base = load_scenario(FIG5_2)
    setup = RobustnessSetup(spec, base, 2.0)
    ics = [ic for block in setup.draw(base, 3, 0, 3) for ic in block]
    runner = in_place_runner(setup, base, spec, 2.0)
    assert runner is not None and runner.stepper == "compiled"
    assert in_place_runner(setup, base, spec, 2.0, stepper="drake") is None

    def no_build(*a, **k):
        raise AssertionError("retarget built a diagram")
    own = []
    for ic in ics:
        own.append(SampleRunner(setup.scenario(base, ic), 2.0).simulate(ic))
    monkeypatch.setattr(simulate, "build", no_build)     # what set_loop_parameters builds with
    for ic, ref in zip(ics, own):
        assert runner.retarget(setup.scenario(base, ic))
        rec = runner.simulate(ic)
        for k in ("steps", "final_position_error_m", "final_attitude_error_rad",
                  "max_excursion_m", "settling_time_s", "angle_travelled_rad"):
            assert rec[k] == ref[k], k


def test_the_per_sample_validation_finds_the_first_non_finite_number_as_before():
    """check_numbers' fast pass (no key paths) accepts what the walk accepts and, on a NaN
    or an infinity anywhere, names the same first key as the walk does."""
    import copy
    import math

    from se3drake.core.errors import InputError
    from se3drake.scenarios.validation import _walk, check_numbers

    sc = load_scenario(ROOT / "diagrams" / "design" / "crazyflie_wind_integral.yaml")
    check_numbers(sc)
    leaves = list(_walk(sc, ""))
    assert len(leaves) > 30
    for k in (0, 7, len(leaves) // 2, len(leaves) - 1):
        bad = copy.deepcopy(sc)
        key = leaves[k][0]
        # set the k-th number of the tree to a non-finite value, by its key path
        head, _, last = key.rpartition(".")
        obj = bad
        for part in head.split(".") if head else ():
            name, *idx = part.replace("]", "").split("[")
            obj = getattr(obj, name)
            for i in idx:
                obj = obj[int(i)]
        name, *idx = last.replace("]", "").split("[")
        if idx:
            target = getattr(obj, name)
            for i in idx[:-1]:
                target = target[int(i)]
            target[int(idx[-1])] = math.inf
        else:
            setattr(obj, name, math.nan)
        with pytest.raises(InputError, match=rf"^{key.replace('[', '.').replace(']', '.')} "
                                             "must be a finite number"):
            check_numbers(bad)
