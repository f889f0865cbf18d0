"""The scenario loader's bounds (agents/scenario/limits.py): every case a tester found that
passed `fleet check` and then crashed or misbehaved in `fleet sim` is rejected, naming its key;
values at the bounds load and fly."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.scenario import ScenarioError, load_scenario, parse_scenario
from agents.scenario import limits as lim
from orchestrator.cli import main
from orchestrator.sim import run_sim

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / "scenarios" / "paper_triangle.toml"  # dt 0.1, v_max 6, d_min 4, 5 m 2nd formation

Edit = Callable[[dict[str, Any]], object]


def paper() -> dict[str, Any]:
    return tomllib.loads(PAPER.read_text(encoding="utf-8"))


def edited(edit: Edit) -> dict[str, Any]:
    data = paper()
    edit(data)
    return data


def ring(n: int, spacing: float = 10.0) -> dict[str, Any]:
    """``n`` vehicles on a line ``spacing`` m apart, linked in a ring, one formation."""
    data = paper()
    del data["faults"]
    data["vehicles"] = [{"id": k, "position": [spacing * k, 0.0]} for k in range(1, n + 1)]
    data["links"] = [{"between": [k, k % n + 1]} for k in range(1, n + 1)]
    slots = {str(k): [spacing * k, 0.0] for k in range(1, n + 1)}
    data["formations"] = [{"at": 0.0, "slots": slots}]
    return data


def complete(n: int) -> list[dict[str, Any]]:
    """Every pair of vehicles ``1..n`` linked."""
    return [{"between": [a, b]} for a in range(1, n + 1) for b in range(a + 1, n + 1)]


def set_(table: str, **values: Any) -> Edit:
    return lambda d: d[table].update(values)


def all_slots_at(point: list[float]) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        for f in d["formations"]:
            f["slots"] = {key: list(point) for key in f["slots"]}

    return edit


def misplaced_vehicles(d: dict[str, Any]) -> None:
    del d["vehicles"]
    d["weights"]["vehicles"] = []


def replaced(**top: Any) -> Edit:
    return lambda d: d.update(top)


REJECTIONS: list[tuple[str, Edit | dict[str, Any], str, str]] = [
    # the name is one path component of runs/<mode>/<name>
    ("name-absolute", replaced(name="/some/absolute/path"), "name", "must be a file name"),
    ("name-nul", replaced(name="a\x00b"), "name", "(got 'a\\x00b')"),
    ("name-slash", replaced(name="a/b"), "name", "must be a file name"),
    ("name-dotdot", replaced(name=".."), "name", "must be a file name"),
    ("name-dot", replaced(name="."), "name", "must be a file name"),
    ("name-hidden", replaced(name=".x"), "name", "must be a file name"),
    ("name-empty", replaced(name=""), "name", "must be a non-empty string"),
    ("name-long", replaced(name="x" * 101), "name", "1 to 100"),
    # timing: bounded steps
    ("duration-1e9", set_("timing", duration=1e9), "timing.duration", "must be <= 1e+06"),
    (
        "too-many-steps",
        set_("timing", duration=1e5),
        "timing.duration",
        "gives 1000000 steps of timing.dt = 0.1 s, more than the limit of 100000 steps",
    ),
    ("dt-1e-300", set_("timing", dt=1e-300), "timing.dt", "must be in [0.001, 10] (got 1e-300)"),
    ("dt-huge", set_("timing", dt=1e300), "timing.dt", "must be in [0.001, 10]"),
    # vehicle model and weights
    ("damping-1e300", set_("vehicle", damping=1e300), "vehicle.damping", "must be in [0, 1000]"),
    ("u_max-huge", set_("vehicle", u_max=1e300), "vehicle.u_max", "must be in [0.001, 1000]"),
    ("v_max-tiny", set_("vehicle", v_max=1e-300), "vehicle.v_max", "must be in [0.001, 1000]"),
    ("r-1e308", set_("weights", r=1e308), "weights.r", "must be in [1e-09, 1e+09] (got 1e+308)"),
    ("r-tiny", set_("weights", r=1e-300), "weights.r", "must be in [1e-09, 1e+09]"),
    ("q-1e20", set_("weights", q_position=1e20), "weights.q_position", "must be in [0, 1e+09]"),
    ("slack-huge", set_("weights", slack_linear=1e300), "weights.slack_linear", "[0, 1e+09]"),
    ("d_min-huge", set_("safety", d_min=1e300), "safety.d_min", "must be in [0.001, 10000]"),
    ("mu-huge", set_("reconfiguration", mu=1e300), "reconfiguration.mu", "[0.001, 1000]"),
    ("max_age-huge", set_("reconfiguration", max_age=10**18), "reconfiguration.max_age", "[1, "),
    (
        "lost_after-huge",
        set_("reconfiguration", lost_after=1e300),
        "reconfiguration.lost_after",
        "must be <= 1e+06",
    ),
    # channels
    (
        "t_c-below-dt",
        set_("channels", t_c=0.05),
        "channels.t_c",
        "must be >= timing.dt = 0.1: a fast channel is heard at most once a step",
    ),
    ("slow-latency-huge", set_("channels", slow_latency=1e300), "channels.slow_latency", "1e+06"),
    ("jitter-huge", set_("channels", fast_jitter=1e300), "channels.fast_jitter", "[0, 1e+06]"),
    # positions and velocities
    (
        "position-1e308",
        lambda d: d["vehicles"][0].update(position=[1e308, 0.0]),
        "vehicles[0].position[0]",
        "must be in [-1e+06, 1e+06] (got 1e+308)",
    ),
    (
        "target-position-1e308",
        set_("target", position=[0.0, -1e308]),
        "target.position[1]",
        "must be in [-1e+06, 1e+06]",
    ),
    (
        "slot-1e308",
        lambda d: d["formations"][1]["slots"].update({"2": [1e308, 0.0]}),
        "formations[1].slots.2[0]",
        "must be in [-1e+06, 1e+06]",
    ),
    (
        "initial-speed-above-v_max",
        lambda d: d["vehicles"][1].update(velocity=[1e300, 0.0]),
        "vehicles[1].velocity[0]",
        "must be in [-vehicle.v_max, vehicle.v_max] = [-6, 6] m/s (got 1e+300)",
    ),
    (
        "initial-speed-just-above-v_max",
        lambda d: d["vehicles"][2].update(velocity=[0.0, -6.5]),
        "vehicles[2].velocity[1]",
        "= [-6, 6] m/s (got -6.5)",
    ),
    (
        "target-faster-than-v_max",
        set_("target", velocity=[7.0, 0.0]),
        "target.velocity[0]",
        "= [-6, 6] m/s (got 7.0)",
    ),
    # ids, seed
    (
        "vehicle-id-beyond-bound",
        lambda d: d["vehicles"][0].update(id=99999999999999999),
        "vehicles[0].id",
        f"must be in [1, {lim.MAX_VEHICLE_ID}] (got 99999999999999999)",
    ),
    (
        "vehicle-id-of-5000-digits",
        lambda d: d["vehicles"][0].update(id=10**5000),
        "vehicles[0].id",
        "(got an integer of about 5001 digits)",
    ),
    ("seed-beyond-bound", replaced(seed=2**64), "seed", f"must be in [0, {lim.MAX_SEED}]"),
    (
        "float-of-400-digits",
        set_("timing", duration=10**400),
        "timing.duration",
        "must be finite (got an integer of about 401 digits)",
    ),
    (
        "slot-key-of-5000-digits",
        lambda d: d["formations"][0]["slots"].update({"9" * 5000: [0.0, 0.0]}),
        "formations[0].slots.'99999",
        "slot keys must be vehicle ids",
    ),
    (
        "link-id-of-5000-digits",
        lambda d: d["links"][0].update(between=[1, 10**5000]),
        "links[0].between",
        "is not defined",
    ),
    # linked slots closer than d_min: the closest pair is named
    (
        "d_min-9.99-with-5-m-slots",
        set_("safety", d_min=9.99),
        "formations[1].slots",
        "vehicles 2 and 3 are linked but their slots are 5.00 m apart, below safety.d_min = 9.99",
    ),
    (
        "all-slots-at-one-point",
        ring(3)
        | {"formations": [{"at": 0.0, "slots": {"1": [3.0, 3.0], "2": [3, 3], "3": [3, 3]}}]},
        "formations[0].slots",
        "vehicles 1 and 2 are linked but their slots are 0.00 m apart, below safety.d_min = 4.00",
    ),
    # empty or misplaced lists
    ("vehicles-empty", replaced(vehicles=[]), "vehicles", "must define at least one vehicle"),
    # sizes
    ("too-many-vehicles", ring(65), "vehicles", "at most 64 vehicles (got 65)"),
    (
        "too-many-vehicle-steps",
        ring(40) | {"timing": paper()["timing"] | {"duration": 3000.0}},
        "vehicles",
        "40 vehicles for 30000 steps are 1200000 vehicle-steps, more than the limit of 500000",
    ),
    (
        "too-many-collision-rows",  # 64 vehicles, every pair linked, horizon 200
        ring(64) | {"timing": {"dt": 0.1, "horizon": 200, "duration": 1.0}, "links": complete(64)},
        "links",
        "2016 links with timing.horizon = 200 give 806400 collision rows (2 x links x horizon),"
        f" more than the limit of {lim.MAX_COLLISION_ROWS}",
    ),
    (
        "too-many-formations",
        lambda d: d.update(
            formations=[{"at": float(k), "slots": d["formations"][0]["slots"]} for k in range(1001)]
        ),
        "formations",
        "at most 1000 formations (got 1001)",
    ),
    (
        "too-many-faults",
        lambda d: d.update(faults=d["faults"] * 10_001),
        "faults",
        "at most 10000 fault events (got 10001)",
    ),
    (
        "campaign-scale-beyond-coordinates",
        lambda d: d.update(
            campaign={"fault_time": [0, 1], "formation_scale": [1.0, 1e300], "command_time": [1, 2]}
        ),
        "campaign.formation_scale[1]",
        "beyond the coordinate limit of 1e+06 m",
    ),
]


@pytest.mark.parametrize(
    ("edit", "path", "reason"),
    [pytest.param(e, p, r, id=name) for name, e, p, r in REJECTIONS],
)
def test_rejected_naming_the_key(edit: Edit | dict[str, Any], path: str, reason: str) -> None:
    data = copy.deepcopy(edit) if isinstance(edit, dict) else edited(edit)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "x.toml")
    assert info.value.path.startswith(path), str(info.value)
    assert reason in info.value.reason, str(info.value)
    assert str(info.value) == f"x.toml: {info.value.path}: {info.value.reason}"
    assert "\n" not in str(info.value)


MULTIPLE: list[tuple[str, Edit, list[tuple[str, str]]]] = [
    (
        "every-formation-at-one-point",
        all_slots_at([3.0, 3.0]),
        [
            (f"formations[{k}].slots", "vehicles 1 and 2 are linked but their slots are 0.00 m")
            for k in (0, 1)
        ],
    ),
    (
        "vehicles-below-a-table-header",
        misplaced_vehicles,
        [
            (
                "vehicles",
                "missing required key (but weights.vehicles = [] is there: in TOML a key"
                " written below a [table] header belongs to that table",
            ),
            ("weights.vehicles", "unknown key (expected one of: q_position, q_velocity, r,"),
        ],
    ),
]


@pytest.mark.parametrize(
    ("edit", "expected"), [pytest.param(e, x, id=name) for name, e, x in MULTIPLE]
)
def test_every_error_is_named(edit: Edit, expected: list[tuple[str, str]]) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(edited(edit), "x.toml")
    assert [path for path, _ in info.value.errors] == [path for path, _ in expected]
    for (_, reason), (_, part) in zip(info.value.errors, expected, strict=True):
        assert part in reason, reason
    lines = str(info.value).splitlines()
    assert lines[0] == f"{len(expected)} errors in x.toml:"
    assert lines[1:] == [f"  {path}: {reason}" for path, reason in info.value.errors]


def test_the_base_of_every_rejection_loads() -> None:
    parse_scenario(paper())
    parse_scenario(ring(64))


# ---- files ------------------------------------------------------------------------------------


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "path", "reason"),
    [
        pytest.param("a = " + "9" * 5000, "<toml>", "Exceeds the limit", id="int-of-5000-digits"),
        pytest.param("a = " + "[" * 2000 + "]" * 2000, "<toml>", "nested too deeply", id="deep"),
        pytest.param("#" * (lim.MAX_FILE_BYTES + 1), "<file>", "larger than", id="too-large"),
    ],
)
def test_unreadable_toml_is_a_scenario_error(
    tmp_path: Path, text: str, path: str, reason: str
) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.path == path
    assert reason in info.value.reason


def test_a_key_below_a_table_header_is_found(tmp_path: Path) -> None:
    text = PAPER.read_text(encoding="utf-8")
    start = text.index("[[vehicles]]")
    end = text.index("[[links]]")
    text = text[:start] + text[end:]  # no [[vehicles]] entries ...
    text = text.replace("[safety]\n", "vehicles = []\n\n[safety]\n")  # ... but a key in [weights]
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.path == "vehicles"
    assert "but weights.vehicles = [] is there" in info.value.reason
    assert "top-level keys go before the first header" in info.value.reason


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('name = "paper_triangle"', 'name = "/some/absolute/path"', "name"),
        ("duration = 12.0", "duration = 1e9", "timing.duration"),
        ("t_c = 0.25", "t_c = 0.05", "channels.t_c"),
        ("id = 1\n", "id = 99999999999999999\n", "vehicles[0].id"),
        ("d_min = 4.0", "d_min = 9.99", "formations[1].slots"),
    ],
)
def test_fleet_check_and_sim_reject_with_one_line(
    tmp_path: Path, old: str, new: str, key: str, capsys: pytest.CaptureFixture[str]
) -> None:
    text = PAPER.read_text(encoding="utf-8")
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    for command in ("check", "sim"):
        out = tmp_path / "run"
        argv = [command, str(path)] if command == "check" else ["sim", str(path), "--out", str(out)]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {path}: {key}: ") and err.count("\n") == 1, err
        assert not out.exists()


# ---- values at the bounds load and fly --------------------------------------------------------


def _speeds_at_v_max(d: dict[str, Any]) -> None:
    v = d["vehicle"]["v_max"]
    d["target"]["velocity"] = [v, -v]
    for entry in d["vehicles"]:
        entry["velocity"] = [v, -v]


def _shift(offset: float) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        d["target"]["position"] = [offset, offset]
        for entry in d["vehicles"]:
            entry["position"] = [p + offset for p in entry["position"]]

    return edit


def _largest_id(d: dict[str, Any]) -> None:
    big = lim.MAX_VEHICLE_ID
    for entry in d["vehicles"]:
        entry["id"] = big if entry["id"] == 2 else entry["id"]
    for link in d["links"]:
        link["between"] = [big if v == 2 else v for v in link["between"]]
    for f in d["formations"]:
        f["slots"] = {(str(big) if k == "2" else k): p for k, p in f["slots"].items()}
    for fault in d["faults"]:
        fault["vehicle"] = big if fault["vehicle"] == 2 else fault["vehicle"]


CORNERS: dict[str, Edit] = {
    "dt-min": set_("timing", dt=lim.MIN_DT, duration=1.0),
    "dt-max": lambda d: (
        set_("timing", dt=lim.MAX_DT, duration=30.0)(d),
        set_("channels", t_c=lim.MAX_DT)(d),
        set_("reconfiguration", lost_after=2 * lim.MAX_DT)(d),
    ),
    "damping-max": set_("vehicle", damping=lim.MAX_DAMPING),
    "u_max-min": set_("vehicle", u_max=lim.MIN_ACCEL),
    "u_max-max": set_("vehicle", u_max=lim.MAX_ACCEL),
    "weights-max": set_(
        "weights",
        q_position=lim.MAX_WEIGHT,
        q_velocity=lim.MAX_WEIGHT,
        s_position=lim.MAX_WEIGHT,
        s_velocity=lim.MAX_WEIGHT,
        slack_linear=lim.MAX_WEIGHT,
        slack_quadratic=lim.MAX_WEIGHT,
        r=lim.MIN_INPUT_WEIGHT,
    ),
    "r-max": set_("weights", q_position=0, q_velocity=0, r=lim.MAX_WEIGHT),
    "mu-min": set_("reconfiguration", mu=lim.MIN_ACCEL),
    "speeds-at-v_max": _speeds_at_v_max,
    "far-from-the-origin": _shift(lim.MAX_COORD - 20.0),
    "largest-id": _largest_id,
    "longest-delays": set_("channels", slow_latency=lim.MAX_TIME, slow_jitter=lim.MAX_TIME),
}


@pytest.mark.parametrize("edit", list(CORNERS.values()), ids=list(CORNERS))
def test_values_at_the_bounds_load_and_fly(edit: Edit) -> None:
    sc = parse_scenario(edited(edit))
    steps = min(sc.steps, 3)
    short = dataclasses.replace(
        sc, timing=dataclasses.replace(sc.timing, duration=steps * sc.timing.dt)
    )
    record = run_sim(short)
    assert record.positions.shape[0] == steps + 1
    assert np.isfinite(record.positions).all()
