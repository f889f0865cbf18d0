"""The model's set-up matrices handed from the orchestrator to a vehicle: the same bits as the
vehicle's own computation, used only for the inputs they were computed from."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.dynamics import discretize
from agents.mission import Mission, mission_for
from agents.model_setup import SETUP_FILE, ModelSetup, setup_from
from agents.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def assert_same_mission(a: Mission, b: Mission) -> None:
    for x, y in ((a.model.A, b.model.A), (a.model.B, b.model.B)):
        assert bits(x) == bits(y)
    wa, wb = a.controller.weights, b.controller.weights
    for x, y in ((wa.Q, wb.Q), (wa.R, wb.R), (wa.P, wb.P), (wa.S, wb.S)):
        assert bits(x) == bits(y)


def scenario_with(damping: float, dt: float, q: float, r: float) -> Scenario:
    sc = load_scenario(PAPER)
    return dataclasses.replace(
        sc,
        vehicle=dataclasses.replace(sc.vehicle, damping=damping),
        timing=dataclasses.replace(sc.timing, dt=dt),
        weights=dataclasses.replace(sc.weights, q_position=q, r=r),
    )


def test_a_written_setup_gives_the_vehicle_the_bits_it_would_compute(tmp_path: Path) -> None:
    sc = load_scenario(PAPER)
    ModelSetup.of(sc).write(tmp_path / SETUP_FILE)
    setup = ModelSetup.read(tmp_path / SETUP_FILE)
    for vid in sc.vehicle_ids:
        assert_same_mission(mission_for(sc, vid, setup), mission_for(sc, vid))


@given(
    damping=st.floats(0.0, 3.0),
    dt=st.floats(0.01, 0.5),
    q=st.floats(0.0, 100.0),
    r=st.floats(0.01, 10.0),
)
@settings(max_examples=40, deadline=None)
def test_the_round_trip_is_exact_for_any_inputs(
    damping: float, dt: float, q: float, r: float
) -> None:
    sc = scenario_with(damping, dt, q, r)
    setup = ModelSetup.of(sc)
    doc = json.loads(setup.to_json())
    back = ModelSetup.read_doc(doc)
    assert back.axis == setup.axis
    assert bits(back.P) == bits(setup.P)
    vid = sc.vehicle_ids[0]
    assert_same_mission(mission_for(sc, vid, back), mission_for(sc, vid))


def test_a_setup_of_other_inputs_is_not_used() -> None:
    sc = load_scenario(PAPER)
    other = ModelSetup.of(scenario_with(sc.vehicle.damping + 0.25, sc.timing.dt, 5.0, 0.5))
    mine = mission_for(sc, sc.vehicle_ids[0], other)
    assert_same_mission(mine, mission_for(sc, sc.vehicle_ids[0]))
    expected = discretize(sc.vehicle.damping, sc.timing.dt, sc.vehicle.u_max, sc.vehicle.v_max)
    assert bits(mine.model.A) == bits(expected.A)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("format", "something/1"),
        ("axis", [0.1, 0.9, 0.005]),
        ("axis", [0.1, 0.9, 0.005, "0.1"]),
        ("P", [[1.0] * 4] * 3),
        ("P", [[1.0] * 4, [1.0] * 4, [1.0] * 4, [1.0] * 3]),
        ("P", [[float("nan")] * 4] * 4),
        ("Q", [[1] * 4] * 4),
        ("R", None),
        ("dt", [0.1]),
        ("damping", True),
    ],
)
def test_a_malformed_setup_is_refused(key: str, value: object) -> None:
    doc = json.loads(ModelSetup.of(load_scenario(PAPER)).to_json())
    doc[key] = value
    with pytest.raises(ValueError):
        ModelSetup.read_doc(doc)


def test_without_a_usable_file_the_vehicle_computes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert setup_from(None) is None
    assert setup_from(tmp_path / "absent.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert setup_from(tmp_path / "bad.json") is None
    assert capsys.readouterr().err.count("computing the model's matrices") == 2


def test_a_vehicle_imports_no_scipy_linalg() -> None:
    code = "import sys, agents.__main__; print('scipy.linalg' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
