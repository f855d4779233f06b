"""Scenario files: validation messages name the key path, --set overrides,
row scenarios, and every shipped file in scenarios/ loads."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from twin import scenario as scn
from twin.errors import ScenarioError

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((REPO / "scenarios").glob("*.toml"))


def refused(data: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        scn.validate(data)
    return str(info.value)


# ---- validation ----------------------------------------------------------------------------------
def test_defaults_validate():
    sc = scn.validate({})
    assert sc.hole.clearance_um == 25.0
    assert sc.rows == []


def test_unknown_key_is_refused_naming_its_path():
    msg = refused({"hole": {"clearence_um": 25.0}})
    assert "hole.clearence_um" in msg
    assert "unknown key" in msg


def test_unknown_top_level_table_is_refused():
    msg = refused({"holes": {"clearance_um": 25.0}})
    assert "holes" in msg and "unknown key" in msg


def test_unknown_key_in_a_row_is_refused():
    msg = refused({"rows": [{"label": "a", "sett": {}}]})
    assert "rows.0.sett" in msg


def test_wrong_type_is_refused_naming_its_path():
    msg = refused({"hole": {"clearance_um": "wide"}})
    assert "hole.clearance_um" in msg


@pytest.mark.parametrize("key", ["pass_speed_mm_s", "sniff_speed_mm_s", "search_speed_mm_s", "xy_speed_mm_s",
                                 "z_speed_mm_s", "peg_pass_speed_mm_s"])
def test_a_speed_below_the_floor_is_refused(key):
    """1e-9 mm/s ran, and reported cycles of 2,500 years: a slip, refused like a jog's."""
    msg = refused({"motion": {key: 1e-9}})
    assert f"motion.{key}" in msg and "0.01" in msg
    slowest = {k: scn.MIN_SPEED_MM_S for k in ("pass_speed_mm_s", "sniff_speed_mm_s", "search_speed_mm_s",
                                               "xy_speed_mm_s", "z_speed_mm_s", "peg_pass_speed_mm_s")}
    assert scn.validate({"motion": slowest}).motion.model_dump()[key] == 0.01  # (none beyond xy_speed_mm_s)


def test_a_bad_value_an_override_set_says_so():
    """The file did not say it: the message names the override's value."""
    with pytest.raises(ScenarioError, match=r"paper-1993.toml: hole.clearance_um \(set to -5\): Input should be "
                                            r"greater than 0"):
        scn.load(REPO / "scenarios/paper-1993.toml", {"hole.clearance_um": -5})


def test_wrong_type_for_a_table():
    msg = refused({"hole": 25.0})
    assert "hole" in msg


@pytest.mark.parametrize("value", [-1.0, 0.0, math.inf, math.nan])
def test_clearance_must_be_positive_and_finite(value):
    msg = refused({"hole": {"clearance_um": value}})
    assert "hole.clearance_um" in msg


@pytest.mark.parametrize("beam", ["m", "n", "p"])
def test_beam_at_90_degrees_is_refused(beam):
    msg = refused({"crossbeam": {beam: {"angle_deg": 90.0, "through_mm": [400.0, 662.0]}}})
    assert f"crossbeam.{beam}.angle_deg" in msg


def test_beams_n_and_p_must_differ_in_angle():
    msg = refused({"crossbeam": {"n": {"angle_deg": 30.0, "through_mm": [400.0, 662.0]},
                                 "p": {"angle_deg": 25.0, "through_mm": [400.0, 662.0]}}})
    assert "crossbeam" in msg


def test_latency_range_must_be_ordered():
    msg = refused({"crossbeam": {"latency_min_us": 60.0, "latency_max_us": 50.0}})
    assert "latency_max_us" in msg


def test_hole_off_the_platen_is_refused():
    msg = refused({"fixture": {"holes_mm": [[400.0, 1050.0], [900.0, 1050.0]]}})
    assert "fixture.holes_mm[1]" in msg
    assert "off" in msg


def test_bin_off_the_platen_is_refused():
    assert "bin.pick_mm" in refused({"bin": {"pick_mm": [400.0, -5.0]}})


def test_position_needs_two_coordinates():
    assert "bin.pick_mm" in refused({"bin": {"pick_mm": [400.0]}})


def test_row_labels_must_be_unique():
    assert "labels must be unique" in refused({"rows": [{"label": "a"}, {"label": "a"}]})


def test_sniffer_mount_is_one_of_two():
    assert "sniffer.mount" in refused({"sniffer": {"mount": "wrist"}})


# ---- --set overrides -----------------------------------------------------------------------------
def test_override_sets_a_nested_value():
    out = scn.apply_overrides({"hole": {"depth_mm": 12.0}}, {"hole.clearance_um": 30.0, "sniffer.mount": "gripper"})
    # a table the data lacks starts from its defaults (so its required keys stay set)
    assert out == {"hole": {"depth_mm": 12.0, "clearance_um": 30.0},
                   "sniffer": {**scn.SnifferCfg().model_dump(), "mount": "gripper"}}


def test_override_of_one_key_of_a_table_with_required_keys():
    """`--set crossbeam.n.angle_deg=30` on a file that does not write beam n out:
    the beam keeps its default line (through_mm is required)."""
    sc = scn.validate(scn.apply_overrides({}, {"crossbeam.n.angle_deg": 30.0, "crossbeam.p.angle_deg": -50.0}))
    assert sc.crossbeam.n.angle_deg == 30.0 and sc.crossbeam.n.through_mm == [400.0, 662.0]
    assert sc.crossbeam.p.angle_deg == -50.0


def test_override_does_not_touch_its_input():
    data = {"hole": {"clearance_um": 25.0}}
    scn.apply_overrides(data, {"hole.clearance_um": 30.0})
    assert data == {"hole": {"clearance_um": 25.0}}


def test_override_of_an_unknown_path_names_it():
    with pytest.raises(ScenarioError) as info:
        scn.apply_overrides({}, {"hole.clearence_um": 30.0})
    msg = str(info.value)
    assert "'hole.clearence_um'" in msg
    assert "clearance_um" in msg  # the valid keys at that level are listed


def test_override_of_an_unknown_top_level_names_it():
    with pytest.raises(ScenarioError, match="'nothing.here'"):
        scn.apply_overrides({}, {"nothing.here": 1})


def test_override_below_a_value_is_refused():
    with pytest.raises(ScenarioError, match="hole.clearance_um is a value"):
        scn.apply_overrides({}, {"hole.clearance_um.x": 1})


def test_override_value_is_validated_on_load(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[scenario]\nname = "t"\n')
    with pytest.raises(ScenarioError, match="hole.clearance_um"):
        scn.load(f, {"hole.clearance_um": -3.0})
    assert scn.load(f, {"hole.clearance_um": 40}).hole.clearance_um == 40.0


# ---- parse_value ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("text", "value"), [
    ("1.5", 1.5),
    ("26", 26),
    ("-3", -3),
    ("1e-3", 1e-3),
    ("true", True),
    ("false", False),
    ("gripper", "gripper"),
    ("baseline", "baseline"),
    ('"two words"', "two words"),
    ("[400.0, 650.0]", [400.0, 650.0]),
    ("[[1, 2], [3, 4]]", [[1, 2], [3, 4]]),
    ("{ attempted = 100, successful = 99 }", {"attempted": 100, "successful": 99}),
    ("[]", []),
])
def test_parse_value(text, value):
    got = scn.parse_value(text)
    assert got == value
    assert type(got) is type(value)


@pytest.mark.parametrize("text", ["", "1.5.5", "[1, 2", "two words", "a=b", "{x}"])
def test_parse_value_refuses_what_is_not_a_value(text):
    with pytest.raises(ScenarioError):
        scn.parse_value(text)


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_parse_value_round_trips_floats(x):
    assert scn.parse_value(repr(x)) == x


@given(st.integers(min_value=-(2**63), max_value=2**63 - 1))
def test_parse_value_round_trips_integers(n):
    assert scn.parse_value(str(n)) == n


# ---- rows ----------------------------------------------------------------------------------------
def test_row_scenario_applies_the_rows_set():
    base = scn.load(REPO / "scenarios" / "paper-1993.toml")
    chamfered = next(r for r in base.rows if r.label == "26 um, chamfer")
    sc = scn.row_scenario(base, chamfered)
    assert sc.hole.clearance_um == 26.0
    assert sc.hole.chamfer_mm == 0.5
    assert sc.rows == []
    # the base is untouched, and everything the row does not set is the base's
    assert base.hole.clearance_um == 25.0 and base.hole.chamfer_mm == 0.0
    assert sc.model_dump(exclude={"hole", "rows"}) == base.model_dump(exclude={"hole", "rows"})


def test_row_scenario_wins_over_the_base():
    base = scn.validate({"hole": {"clearance_um": 40.0}, "rows": [{"label": "r", "set": {"hole.clearance_um": 26.0}}]})
    assert scn.row_scenario(base, base.rows[0]).hole.clearance_um == 26.0


def test_row_with_an_unknown_path_names_the_row_and_the_path():
    base = scn.validate({"rows": [{"label": "bad row", "set": {"hole.nope": 1}}]})
    with pytest.raises(ScenarioError) as info:
        scn.row_scenario(base, base.rows[0])
    assert "'hole.nope'" in str(info.value)


def test_row_with_an_invalid_value_names_the_row():
    base = scn.validate({"rows": [{"label": "bad row", "set": {"hole.clearance_um": -1.0}}]})
    with pytest.raises(ScenarioError) as info:
        scn.row_scenario(base, base.rows[0])
    msg = str(info.value)
    assert "bad row" in msg and "hole.clearance_um" in msg


# ---- files ---------------------------------------------------------------------------------------
def test_load_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no scenario file"):
        scn.load(tmp_path / "absent.toml")


def test_load_invalid_toml(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[hole\nclearance_um = 25\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        scn.load(f)


def test_load_error_names_the_file(tmp_path):
    f = tmp_path / "typo.toml"
    f.write_text("[hole]\nclearence_um = 25.0\n")
    with pytest.raises(ScenarioError) as info:
        scn.load(f)
    assert "typo.toml" in str(info.value) and "hole.clearence_um" in str(info.value)


def test_the_shipped_scenarios_are_there():
    names = {p.stem for p in SCENARIOS}
    assert {"paper-1993", "paper-1993-fig3", "baseline-no-sensing"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_scenario_file_loads(path):
    sc = scn.load(path)
    assert sc.scenario.name == path.stem
    for row in sc.rows:  # and every row's overrides are valid too
        scn.row_scenario(sc, row)


TABLE_1 = [("25 um, no chamfer", 25.0, 0.0, 99), ("26 um, chamfer", 26.0, 0.5, 99),
           ("26 um, no chamfer", 26.0, 0.0, 100)]


@pytest.mark.parametrize("name", ["paper-1993", "paper-1993-fig3", "baseline-no-sensing"])
def test_table_1_rows(name):
    sc = scn.load(REPO / "scenarios" / f"{name}.toml")
    assert sc.campaign.trials == 100
    got = []
    for row in sc.rows:
        rsc = scn.row_scenario(sc, row)
        got.append((row.label, rsc.hole.clearance_um, rsc.hole.chamfer_mm, row.paper.successful))
        assert row.paper.attempted == 100
    assert got == TABLE_1


def test_variants_differ_from_paper_1993_only_where_they_say():
    paper = scn.load(REPO / "scenarios" / "paper-1993.toml")
    fig3 = scn.load(REPO / "scenarios" / "paper-1993-fig3.toml")
    base = scn.load(REPO / "scenarios" / "baseline-no-sensing.toml")
    assert fig3.sniffer.mount == "gripper" and paper.sniffer.mount == "module"
    assert base.strategy.kind == "baseline" and paper.strategy.kind == "informed"
    skip = {"scenario", "sniffer"}
    assert fig3.model_dump(exclude=skip) == paper.model_dump(exclude=skip)
    skip = {"scenario", "strategy"}
    assert base.model_dump(exclude=skip) == paper.model_dump(exclude=skip)
    assert base.strategy.model_dump(exclude={"kind"}) == paper.strategy.model_dump(exclude={"kind"})


def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_files_state_only_the_physics_defaults(path):
    """The shipped files write some parameters out for the reader; each must be
    the schema's default (the twin-physics value), never a value tuned to a result.
    Only the experiment's own choices (name, campaign, the strategy's kind and
    fits, sniffer mount, what the controller is told of the parts, the part's
    shape, rows) may differ."""
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    defaults = scn.Scenario().model_dump()
    own = {"scenario", "campaign", "rows", "strategy.kind", "strategy.cylinder_fit", "strategy.hole_pattern",
           "sniffer.mount", "fixture.guess", "bin.guess",  # (the guesses: what the controller is told)
           "peg.shape", "peg.vertices_mm", "strategy.turn",  # (the part, and how a prism is squared to its hole)
           "sweep"}
    for key, value in _leaves({k: v for k, v in raw.items() if k not in own}):
        if key in own:
            continue
        node = defaults
        for part in key.split("."):
            node = node[part]
        assert value == node, f"{path.name}: {key} = {value!r}, but the default is {node!r}"
