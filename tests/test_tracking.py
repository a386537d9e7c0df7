"""Trajectory tracking through the two-stage loop of Figure 4.1 (issue 12).

The shipped tracking scenarios fly their references (rms of |x - x_d(t)| after the first
lap or leg below 5 cm); a hover reference is regulation; bad references are input errors
at load; a tracking loop is refused by the linearisation (no equilibrium) while a hover
reference is analysed like the regulation loop.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from se3drake.cli.app import main
from se3drake.core.errors import InputError
from se3drake.scenarios.tracking import load_scenario
from se3drake.run.simulate import run
from se3drake.scenarios.tracking import reference_positions
from se3drake.run.summary import summarize

ROOT = Path(__file__).resolve().parents[1]
TRACKING = sorted((ROOT / "diagrams/tracking").glob("*.yaml"))


def test_the_three_tracking_scenarios_are_shipped():
    assert {p.stem for p in TRACKING} >= {"waypoints_box", "figure_eight", "circle_r10_v3"}


@pytest.mark.parametrize("path", TRACKING, ids=[p.stem for p in TRACKING])
def test_tracking_scenarios_fly_their_reference(path):
    sc = load_scenario(path)
    res = run(sc, progress=False)
    s = summarize(res)
    assert s["status"] == "completed"
    assert s["rms_tracking_error_m"] < 0.05, s
    assert s["final_tracking_error_m"] < 0.05
    # the error is measured to the moving point, recomputed here from the reference law
    xd = np.array([sc.reference.jet(float(t))[0:3] for t in res.t[-5:]], dtype=float)
    assert np.linalg.norm(res.x[-1] - xd[-1]) == pytest.approx(s["final_tracking_error_m"])
    # and the reference moves: the run is not a hover in disguise
    assert np.ptp(reference_positions(sc, res.t), axis=0).max() > 3.0


def test_trajectory_csv_has_the_reference_columns(tmp_path):
    out = tmp_path / "out"
    assert main(["simulate", str(ROOT / "diagrams/tracking/figure_eight.yaml"), "--out",
                 str(out), "--duration", "3", "--no-plots"]) == 0
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["xd1", "xd2", "xd3"]
    data = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    sc = load_scenario(ROOT / "diagrams/tracking/figure_eight.yaml")
    k = len(data) // 2
    assert data[k, -3:] == pytest.approx(np.asarray(sc.reference.jet(data[k, 0])[0:3],
                                                    dtype=float), abs=1e-8)
    s = json.loads((out / "summary.json").read_text())
    for key in ("rms_tracking_error_m", "max_tracking_error_m", "final_tracking_error_m"):
        assert key in s


def test_a_hover_reference_is_regulation():
    """!Hover at the target is today's regulation: the same run to round-off."""
    a = load_scenario(None)
    b = load_scenario(data=(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml")
                      .read_text() + "reference: !Hover {position: [0.0, 0.0, 0.0]}\n")
    ra, rb = run(a, duration=4.0, progress=False), run(b, duration=4.0, progress=False)
    n = min(len(ra.t), len(rb.t))
    assert np.max(np.abs(ra.x[-1] - rb.x[-1])) < 1e-6
    assert n > 10


BAD_REFERENCES = [
    ("one_waypoint", "reference: !Waypoints {points: [[0, 0, 0]], times: [0.0]}\n",
     "points"),
    ("times_not_increasing",
     "reference: !Waypoints {points: [[0, 0, 0], [1, 0, 0], [2, 0, 0]], times: [0, 2, 1]}\n",
     "times"),
    ("lengths", "reference: !Waypoints {points: [[0, 0, 0], [1, 0, 0]], times: [0, 1, 2]}\n",
     "times"),
    ("nan_point", "reference: !Waypoints {points: [[0, 0, .nan], [1, 0, 0]], times: [0, 1]}\n",
     "points"),
    ("circle_too_fast",
     "reference: !Circle {center: [0, 0, -2], radius: 10.0, speed: 15.0}\n", "M2"),
    ("negative_radius", "reference: !Circle {radius: -1.0}\n", "radius"),
    ("unknown_reference", "reference: !Spiral {}\n", "!Spiral"),
    ("yaw_reference_without_reference",
     "extraction: !RotationExtraction {heading: !YawReference {}}\n", "YawReference"),
]


@pytest.mark.parametrize("case", BAD_REFERENCES, ids=[c[0] for c in BAD_REFERENCES])
def test_bad_references_are_input_errors(case, tmp_path, capsys):
    name, text, needle = case
    f = tmp_path / f"{name}.yaml"
    f.write_text(text)
    with pytest.raises(InputError, match=needle):
        load_scenario(f)
    assert main(["simulate", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(f) in err


def test_the_saturation_margin_error_says_by_how_much_and_when(tmp_path):
    f = tmp_path / "fast.yaml"
    f.write_text("reference: !Circle {center: [0, 0, -2], radius: 10.0, speed: 15.0}\n")
    with pytest.raises(InputError) as e:
        load_scenario(f)
    msg = str(e.value)
    assert "22.5" in msg or "17.5" in msg          # a = v^2 / r = 22.5 m/s^2, 17.5 over M2
    assert "t =" in msg or "at t" in msg


def test_linearize_refuses_a_moving_reference_and_analyses_hover(tmp_path, capsys):
    code = main(["linearize", str(ROOT / "diagrams/tracking/circle_r10_v3.yaml"), "--out",
                 str(tmp_path / "lin")])
    err = capsys.readouterr().err
    assert code == 2 and "no equilibrium" in err and "Traceback" not in err
    from se3drake.studies.stability import linearize_scenario
    plain = linearize_scenario(load_scenario(None))
    hover = linearize_scenario(load_scenario(
        data="reference: !Hover {position: [0.0, 0.0, 0.0]}\n"))
    assert hover["verdict"] == plain["verdict"] == "asymptotically stable"
    la = np.sort_complex(np.array([complex(*z) for z in plain["eigenvalues"]]))
    lb = np.sort_complex(np.array([complex(*z) for z in hover["eigenvalues"]]))
    assert np.max(np.abs(la - lb)) < 1e-6


@pytest.mark.parametrize("name", ["waypoints_box", "circle_r10_v3"])
def test_feedforward_is_exact_along_a_tracking_run(name):
    """Along a logged tracking run, Omega_d is (R_d^T dR_d/dt)^v and dOmega_d/dt the
    derivative of Omega_d, both by central differences of the logged R_d and Omega_d:
    exact to the differencing and integration error (Remarks 4.3.2, 4.3.5).  The run is
    the compiled loop with a logger on the extraction's output."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import LogVectorOutput
    from se3drake.run.compiled import compile_loop
    from se3drake.run.simulate import build, configure_simulator, initialize_context
    sc = load_scenario(ROOT / f"diagrams/tracking/{name}.yaml")
    sc.simulation.accuracy = 1e-10
    sc.simulation.max_step = 0.002
    h = 0.002

    def make(b):
        loop = build(sc, log=False, builder=b)
        LogVectorOutput(loop.extraction.GetOutputPort("attitude_reference"), b,
                        h).set_name("reference_logger")
        return loop
    cl = compile_loop(make, key=f"test_feedforward_along_{name}")
    sim = Simulator(cl.diagram)
    configure_simulator(sim, sc.simulation)
    rctx = cl.reference_diagram.CreateDefaultContext()
    initialize_context(sc, cl.reference, rctx)
    cl.set_state_from(rctx, sim.get_mutable_context())
    sim.AdvanceTo(8.0)
    logger = cl.diagram.GetSubsystemByName("reference_logger")
    log = logger.FindLog(sim.get_context())
    t, D = log.sample_times(), log.data().T
    Rd = D[:, 1:10].reshape(-1, 3, 3)
    W, W1 = D[:, 10:13], D[:, 13:16]
    k = np.nonzero(t > 1.0)[0][1:-1]                 # past the start-up transient
    dt = (t[k + 1] - t[k - 1])
    dR = (Rd[k + 1] - Rd[k - 1]) / dt[:, None, None]
    S = np.einsum("nji,njk->nik", Rd[k], dR)         # R_d^T dR_d/dt = hat(Omega_d)
    W_fd = np.column_stack([S[:, 2, 1], S[:, 0, 2], S[:, 1, 0]])
    W1_fd = (W[k + 1] - W[k - 1]) / dt[:, None]
    assert np.abs(W[k]).max() > 0.05                 # the reference really turns
    assert np.abs(W_fd - W[k]).max() < 1e-4 * max(1.0, np.abs(W[k]).max())
    assert np.abs(W1_fd - W1[k]).max() < 1e-3 * max(1.0, np.abs(W1[k]).max())
