"""The second round of hostile inputs (issue 18), as one table.

Each row is what a user (or a folder someone else prepared) could hand the command line:
a scenario text, an option, a planted manifest, a special file.  Every row must give
its exit code with one line on stderr naming the key, option or file, no traceback, and
leave every file outside ``--out`` as it was (a victim folder beside the output folder
is hashed before and after).  The rows that need a real run of a block (every tagged
block of the schemas) are in ``tests/test_every_block_cli.py``; the fixes themselves are
tested in detail in ``test_manifest_safety.py``, ``test_memory_and_files.py``,
``test_silent_results.py`` and ``test_clear_messages.py``.
"""

import hashlib
import json
import os
from pathlib import Path

import pytest

from se3drake.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
FIG3_4 = (ROOT / "diagrams/thesis/fig3_4_path_circle_alpha3.yaml").read_text()
LINE = (ROOT / "diagrams/formation/line_with_link_delay.yaml").read_text()
HIL = ROOT / "diagrams/thesis/fig6_3_coaxial_hil.yaml"

TWO_AT_ONE_POINT = """vehicles:
  - {vehicle: {mass: 2.0}, initial: {position: [1, 1, 0]}, offset: [0, 0, 0],
     extraction: !RotationExtraction {}, tracker: !ModifiedTrace {}}
  - {vehicle: {mass: 2.0}, initial: {position: [1, 1, 0]}, offset: [-2, 1, 0],
     extraction: !RotationExtraction {}, tracker: !ModifiedTrace {}}
graph: {kind: leader_follower, leader: 0, edges: [[1, 0]]}
target: {position: [0, 0, -2]}
"""
TWO_IN_ONE_SLOT = TWO_AT_ONE_POINT.replace("initial: {position: [1, 1, 0]}, offset: [-2, 1, 0]",
                                           "initial: {position: [3, 1, 0]}, offset: [0, 0, 0]")
DEEP = "(" * 150 + "x1" + ")" * 150


def _manifest(entry):
    def plant(out: Path, victim: Path):
        out.mkdir()
        target = entry if entry != "ABSOLUTE" else str(victim)
        (out / ".se3drake-files.json").write_text(json.dumps({"files": ["summary.json",
                                                                          target]}))
    return plant


#: (id, verb, scenario text ("" for none), options after the file, exit code, text the
#:  message must contain, set-up of the out folder or None)
CASES = [
    ("manifest_parent", ["simulate"], "", [], 2, "../victim/victim.txt",
     _manifest("../victim/victim.txt")),
    ("manifest_absolute", ["simulate"], "", [], 2, ".se3drake-files.json",
     _manifest("ABSOLUTE")),
    ("manifest_absolute_force", ["simulate"], "", ["--force"], 2, ".se3drake-files.json",
     _manifest("ABSOLUTE")),
    ("waypoint_times_past_every_ceiling", ["simulate"],
     "reference: !Waypoints {points: [[0, 0, -2], [4, 0, -2]], times: [0.0, 2.0e9]}\n",
     [], 2, "times", None),
    ("formation_members_at_one_point", ["simulate"], TWO_AT_ONE_POINT, [], 2,
     "initial.position", None),
    ("formation_members_in_one_slot", ["simulate"], TWO_IN_ONE_SLOT, [], 2, "offset", None),
    ("link_delay_longer_than_the_run", ["simulate"],
     LINE.replace("link_delay: {period: 0.05, delay: 0.05}",
                  "link_delay: {period: 0.05, delay: 1000.0}"),
     ["--duration", "5"], 2, "link_delay.delay", None),
    ("hold_delay_longer_than_the_run", ["simulate"],
     HIL.read_text().replace("  delay: 0.2\n", "  delay: 1000.0\n"),
     ["--duration", "5"], 2, "sample_and_hold.delay", None),
    ("position_1e308", ["simulate"], "initial: {position: [1.0e308, 0, 0]}\n", [], 2,
     "initial.position", None),
    ("target_1e308", ["simulate"], "target_position: [0, 0, 1.0e308]\n", [], 2,
     "target_position", None),
    ("vertical_heading", ["simulate"],
     "extraction: !RotationExtraction {heading: !ConstantHeading {direction: [0, 0, 1]}}\n",
     [], 2, "heading (!ConstantHeading).direction", None),
    ("deep_expression", ["simulate"],
     FIG3_4.replace("  speed: 3.0\n", f'  alpha_expr: "{DEEP}"\n'), [], 2, "alpha_expr", None),
    ("unknown_tag", ["simulate"], "tracker: !include other.yaml\n", [], 2, "!include", None),
    ("vehicle_outside_the_folder", ["simulate"], "vehicle: ../../../../etc/passwd\n", [], 2,
     "vehicle", None),
    ("vehicle_absolute_path", ["simulate"], "vehicle: /etc/passwd\n", [], 2, "vehicle", None),
    ("linearize_overflowing_gain", ["linearize"], "tracker: !ModifiedTrace {KR: 1.0e308}\n",
     [], 2, "tracker.KR", None),
    ("vary_negative_scale", ["robustness"], "", ["--vary", "mass_scale=-1,1", "--samples", "2"],
     2, "--vary mass_scale", None),
]


def _digest(folder: Path):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _check(code, err, expected, needle):
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == expected, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert any(needle in ln for ln in lines), err
    assert len([ln for ln in lines if ln.startswith("se3drake ")]) == 1, err


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_hostile_input_is_one_clear_line_and_nothing_outside_out_changes(case, tmp_path,
                                                                         capsys):
    name, verb, text, after, expected, needle, plant = case
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "victim.txt").write_text("a user's file\n")
    out = tmp_path / "out"
    if plant is not None:
        plant(out, victim / "victim.txt")
    before = _digest(victim)
    argv = list(verb)
    if text:
        scenario = tmp_path / "scenario.yaml"
        scenario.write_text(text)
        argv.append(str(scenario))
    elif verb == ["robustness"]:
        argv.append(str(ROOT / "diagrams/thesis/fig5_2_rotation_upside_down.yaml"))
    argv += ["--out", str(out)] + list(after)
    if verb == ["simulate"]:
        argv += ["--no-plots", "--duration", "0.2"] if "--duration" not in after else \
            ["--no-plots"]
    code = main(argv)
    _check(code, capsys.readouterr().err, expected, needle)
    assert _digest(victim) == before


@pytest.mark.parametrize("special", ["fifo", "/dev/zero", "/dev/null", "folder"])
def test_special_files_are_refused_before_reading(special, tmp_path, capsys):
    """A FIFO would block forever and /dev/zero never ends: both are refused by type."""
    if special == "fifo":
        path = tmp_path / "pipe.yaml"
        os.mkfifo(path)
    elif special == "folder":
        path = tmp_path
    else:
        path = Path(special)
    code = main(["simulate", str(path), "--out", str(tmp_path / "o"), "--no-plots"])
    _check(code, capsys.readouterr().err, 2, str(path))


@pytest.mark.parametrize("out", ["/proc/se3drake_x", "/sys/se3drake_x", "/dev/null/x"])
def test_out_in_a_kernel_filesystem_is_an_input_error(out, capsys):
    code = main(["simulate", "--out", out, "--no-plots", "--duration", "0.2"])
    _check(code, capsys.readouterr().err, 2, "--out")


def test_unknown_gain_to_scale_is_named_with_the_known_ones(tmp_path, capsys):
    code = main(["delay-margin", str(HIL), "--out", str(tmp_path / "dm"),
                 "--scale-gains", "name=1,2", "--no-simulate"])
    err = capsys.readouterr().err
    _check(code, err, 2, "--scale-gains")
    assert "tracker." in err or "translational." in err     # the known names are listed
    assert not (tmp_path / "dm" / "delay_margin.json").exists()
