"""The strict configuration reader (uamtool.config): value checks, unknown keys, overrides, dataclass tables."""

from __future__ import annotations

import dataclasses
import math

import pytest

from uamtool import config
from uamtool.control.config import ControllerConfig
from uamtool.errors import ConfigError, InputError


def message(spec: config.Table, doc: object, ctx: config.Context | str = "f.toml") -> str:
    with pytest.raises(ConfigError) as exc:
        config.validate(spec, doc, ctx)
    text = str(exc.value)
    assert "\n" not in text and exc.value.exit_code == 2 and isinstance(exc.value, InputError)
    return text


RATE = config.Table({"imu": config.optional(config.Table({"rate_hz": config.required(config.Number(gt=0.0)),
                                                          "noise": config.optional(config.Number(ge=0.0), 0.0)}))})


@pytest.mark.parametrize(("value", "problem"), [
    (0, "must be > 0, got 0"), (-1, "must be > 0, got -1"), (-0.5, "must be > 0, got -0.5"),
    (math.nan, "must be finite, got nan"), (math.inf, "must be finite, got inf"),
    (-math.inf, "must be finite, got -inf"),
    (True, "must be a number, got true"), ("fast", "must be a number, got 'fast'"), ([1], "must be a number, got [1]"),
    ({"a": 1}, "must be a number, got a table"),
])
def test_a_number_is_finite_in_range_and_not_a_boolean(value, problem):
    assert message(RATE, {"imu": {"rate_hz": value}}) == f"f.toml: imu.rate_hz: {problem}"


def test_valid_values_come_back_with_defaults_and_floats():
    assert config.validate(RATE, {"imu": {"rate_hz": 200}}, "f.toml") == {"imu": {"rate_hz": 200.0, "noise": 0.0}}
    assert isinstance(config.validate(RATE, {"imu": {"rate_hz": 200}}, "f.toml")["imu"]["rate_hz"], float)


def test_unknown_keys_name_the_nearest_valid_key_or_list_the_valid_ones():
    assert message(RATE, {"imu": {"rate_hz": 1, "noize": 0.1}}) == \
        "f.toml: imu.noize: unknown key (did you mean 'noise'?)"
    assert message(RATE, {"gps": {}}) == "f.toml: gps: unknown key (valid keys: imu)"
    assert message(RATE, {"imu": {}}) == "f.toml: imu.rate_hz: missing required field"
    assert message(RATE, {"imu": 3}) == "f.toml: imu: must be a table, got 3"


def test_integers_strings_booleans_lists_and_either():
    spec = config.Table({
        "n": config.optional(config.Integer(ge=1)), "mode": config.optional(config.String(choices=("robust", "exact"))),
        "name": config.optional(config.String()), "flag": config.optional(config.Bool()),
        "v": config.optional(config.vector(3, ge=0.0)), "topic": config.optional(config.Either((
            config.String(), config.Table({"topic": config.required(config.String())})))),
    })
    assert message(spec, {"n": 1.0}) == "f.toml: n: must be an integer, got 1.0"
    assert message(spec, {"n": 0}) == "f.toml: n: must be >= 1, got 0"
    assert message(spec, {"mode": "robst"}) == "f.toml: mode: must be one of 'robust', 'exact', got 'robst' " \
                                               "(did you mean 'robust'?)"
    assert message(spec, {"name": ""}) == "f.toml: name: must not be empty"
    assert message(spec, {"flag": 1}) == "f.toml: flag: must be true or false, got 1"
    assert message(spec, {"v": [1, 2]}) == "f.toml: v: must have 3 entries, got 2"
    assert message(spec, {"v": [1, -2, 3]}) == "f.toml: v[1]: must be >= 0, got -2"
    assert message(spec, {"v": 1}) == "f.toml: v: must be a list of 3 numbers, got 1"
    assert message(spec, {"topic": {"topik": "/x"}}) == "f.toml: topic.topik: unknown key (did you mean 'topic'?)"
    assert message(spec, {"topic": 3}) == "f.toml: topic: must be a string or a table, got 3"


def test_a_problem_in_an_override_is_blamed_on_the_override_not_the_file():
    ctx = config.Context("grasp.toml", {"imu.rate_hz": "--imu-rate", "imu": "batch.toml: set.imu",
                                        "gps.x": "set.gps.x"})
    assert message(RATE, {"imu": {"rate_hz": -1}}, ctx) == "--imu-rate: must be > 0, got -1"
    assert message(RATE, {"imu": {"rate_hz": 1, "noise": -1}}, ctx) == \
        "batch.toml: set.imu: imu.noise: must be >= 0, got -1"
    assert message(RATE, {"gps": {"x": 1}}, ctx) == "set.gps.x: unknown key (valid keys: imu)"
    assert message(RATE, {"imu": {"rate_hz": 1}, "gpx": 1}, config.Context("grasp.toml", {"imu": "o"})) == \
        "grasp.toml: gpx: unknown key (valid keys: imu)"


@dataclasses.dataclass(frozen=True)
class Example:
    gain: float = 1.0
    levels: int | None = 1
    desired: tuple[float, float] = (0.0, 0.0)
    order: tuple[str, ...] | None = None
    mode: str = "a"
    on: bool = False


def test_a_dataclass_table_reads_the_types_of_the_annotations():
    t = config.dataclass_table(Example, specs={"gain": config.Number(gt=0.0)})
    assert set(t.fields) == {f.name for f in dataclasses.fields(Example)}
    assert config.validate(t, {"gain": 2, "levels": 3, "desired": [1, 2], "order": ["x"], "mode": "b", "on": True},
                           "f") == {"gain": 2.0, "levels": 3, "desired": [1.0, 2.0], "order": ["x"], "mode": "b",
                                    "on": True}
    assert message(t, {"gain": 0}) == "f.toml: gain: must be > 0, got 0"
    assert message(t, {"levels": 1.5}) == "f.toml: levels: must be an integer, got 1.5"
    assert message(t, {"desired": [1, 2, 3]}) == "f.toml: desired: must have 2 entries, got 3"
    assert message(t, {"order": [1]}) == "f.toml: order[0]: must be a string, got 1"
    with pytest.raises(TypeError, match="no fields nope"):
        config.dataclass_table(Example, specs={"nope": config.Number()})


def test_every_controller_field_has_a_spec_and_its_own_checks_name_the_file_and_key():
    t = config.controller_table()
    assert set(t.fields) == {f.name for f in dataclasses.fields(ControllerConfig)}
    ctx = config.Context("s.toml")
    assert config.controller_config({"gain_cog": 2.0}, ctx, {}).gain_cog == 2.0
    with pytest.raises(ConfigError, match=r"^s\.toml: controller\.tau: must be > 0 and < 1/max\(gain\)"):
        config.controller_config({"tau": 5.0}, ctx, {"tau": "controller.tau"})
