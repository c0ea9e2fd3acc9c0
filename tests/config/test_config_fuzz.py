"""Fuzzing: any value at any key of a valid configuration file (or a new key, or a key removed) is
either accepted or refused with exit 2 and one line; never another exception (a traceback)."""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uamtool.batch import load_batch, load_thresholds
from uamtool.errors import UamtoolError
from uamtool.io.logs import load_topic_map
from uamtool.io.logs.topicmap import toml_key, toml_value
from uamtool.model.description import load_description
from uamtool.sim.scenario import load_scenario
from uamtool.vision.calibration import parse_tolerances

from .test_config_cli import BATCH, ROOT, _setup_batch

FILES: dict[str, tuple[str, Callable[[Path], Any]]] = {
    "vehicle": ((ROOT / "uamtool/model/vehicles/arcas_octorotor.toml").read_text(), load_description),
    "scenario": ((ROOT / "uamtool/sim/scenarios/plug.toml").read_text(), load_scenario),
    "topic map": ((ROOT / "datasets/plug-stack4/topics.toml").read_text(), load_topic_map),
    "batch": (BATCH, load_batch),
    "thresholds": ((ROOT / "docs/ci/thresholds.toml").read_text(), load_thresholds),
}

TEXT = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=8)
SCALARS = (st.booleans() | st.integers(-(2 ** 63), 2 ** 63 - 1) | st.sampled_from([0, -1, 1, 0.0, -0.5])
           | st.floats(allow_nan=True, allow_infinity=True) | TEXT)
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(TEXT, inner, max_size=3),
                      max_leaves=8)


def _inline(v: Any) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(k)} = {_inline(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    return toml_value(v)


def dump(doc: dict[str, Any]) -> str:
    """A document as TOML text (every table inline), read back the same by tomllib."""
    return "".join(f"{toml_key(k)} = {_inline(v)}\n" for k, v in doc.items())


def _places(node: Any, path: tuple = ()) -> list[tuple]:
    """Every (container path, key or index) of a document, tables and list items included."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else []
    for k, v in items:
        out.append((path, k))
        out += _places(v, (*path, k))
    return out


def _at(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def mutated(doc: dict[str, Any], data: st.DataObject) -> dict[str, Any]:
    doc = copy.deepcopy(doc)
    places = _places(doc)
    path, key = data.draw(st.sampled_from(places))
    parent = _at(doc, path)
    action = data.draw(st.sampled_from(["replace", "replace", "add", "remove"]))
    if action == "replace" or (action == "remove" and isinstance(parent, list)):
        parent[key] = data.draw(VALUES)
    elif action == "add" and isinstance(parent, dict):
        parent[data.draw(TEXT)] = data.draw(VALUES)
    elif action == "add":
        parent.append(data.draw(VALUES))
    else:
        del parent[key]
    return doc


def test_the_dump_reads_back_the_same():
    for text, _ in FILES.values():
        doc = tomllib.loads(text)
        assert tomllib.loads(dump(doc)) == doc


@pytest.mark.parametrize("kind", sorted(FILES))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_value_anywhere_is_accepted_or_one_line_exit_2(tmp_path, kind, data):
    _setup_batch(tmp_path)
    text, load = FILES[kind]
    path = tmp_path / "f.toml"
    path.write_text(dump(mutated(tomllib.loads(text), data)))
    try:
        load(path)
    except UamtoolError as exc:
        assert exc.exit_code == 2 and "\n" not in str(exc) and str(exc), repr(exc)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.text(max_size=20), max_size=3))
def test_any_tolerance_option_is_accepted_or_one_line_exit_2(specs):
    try:
        tol = parse_tolerances(specs)
    except UamtoolError as exc:
        assert exc.exit_code == 2 and "\n" not in str(exc) and str(exc).startswith("--tolerance: ")
    else:
        assert all(v > 0 and v < float("inf") for v in tol.values())


def _dotted(doc: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        out.append(prefix + k)
        if isinstance(v, dict):
            out += _dotted(v, f"{prefix}{k}.")
    return out


GRASP = load_scenario("grasp")
KEYS = _dotted(GRASP.raw)


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(KEYS) | st.builds(lambda k, t: f"{k}.{t}", st.sampled_from(KEYS), TEXT),
                       VALUES, min_size=1, max_size=3))
def test_any_override_is_accepted_or_named_as_the_override(overrides):
    origins = {k: f"--set {k}" for k in overrides}
    try:
        GRASP.with_overrides(overrides, origins)
    except UamtoolError as exc:
        text = str(exc)
        assert exc.exit_code == 2 and "\n" not in text
        assert text.startswith(("--set ", f"{GRASP.source}: ")), text
