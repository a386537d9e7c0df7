"""Every null of summary.json is listed under ``null_values`` (issue 20): a non-finite
number as ``not finite (...)``, an absent value (None: a settling time when the run
never settles, the reason of a completed run, ...) with its meaning."""

import json
import math

import pytest

import se3drake
from se3drake.core import outputs
from se3drake.reports import run_outputs


def _null_paths(obj, path=""):
    if obj is None:
        return [path]
    if isinstance(obj, dict):
        return [p for k, v in obj.items() if k != "null_values"
                for p in _null_paths(v, f"{path}.{k}" if path else k)]
    if isinstance(obj, list):
        return [p for i, v in enumerate(obj) for p in _null_paths(v, f"{path}[{i}]")]
    return []


def test_strict_json_lists_absent_values_when_asked():
    obj = {"a": None, "b": [1.0, math.nan], "c": {"settling_time_s": None}, "d": 2}
    data = json.loads(outputs.strict_json(obj, absent={"settling_time_s": "never settled"}))
    assert data["null_values"] == {"b[1]": "not finite (nan)", "a": outputs.ABSENT,
                                   "c.settling_time_s": "absent: never settled"}
    plain = json.loads(outputs.strict_json(obj))        # other files: non-finite ones only
    assert plain["null_values"] == {"b[1]": "not finite (nan)"}
    assert "null_values" not in json.loads(outputs.strict_json({"d": 2}, absent={}))


@pytest.fixture(scope="module")
def position_run():
    return se3drake.simulate(duration=0.2, backend="diagram")


def test_a_run_that_never_settles_lists_every_null(position_run, tmp_path, monkeypatch):
    real = run_outputs.summarize

    def with_infinity(res):
        return dict(real(res), max_position_error_m=math.inf)
    monkeypatch.setattr(run_outputs, "summarize", with_infinity)
    position_run.write(tmp_path / "o", plots=False)
    text = (tmp_path / "o/summary.json").read_text()
    data = json.loads(text)
    assert data["settling_time_s"] is None and data["max_position_error_m"] is None
    assert set(_null_paths(data)) == set(data["null_values"])
    assert data["null_values"]["max_position_error_m"] == "not finite (+inf)"
    assert data["null_values"]["settling_time_s"].startswith("absent: never settled")
    assert data["null_values"]["status_reason"] == "absent: none (the run completed)"


def test_a_path_run_lists_every_null(tmp_path):
    res = se3drake.simulate("thesis/fig3_4_path_circle_alpha3", duration=0.1,
                            backend="diagram")
    res.write(tmp_path / "p", plots=False)
    data = json.loads((tmp_path / "p/summary.json").read_text())
    nulls = _null_paths(data)
    assert nulls and set(nulls) == set(data["null_values"])
    assert all(v.startswith(("absent", "not finite")) for v in data["null_values"].values())
