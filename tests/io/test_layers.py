"""The package's layers (docs/design.md "Layers"), read from the import statements of every module.

``io`` owns the on-disk formats and sits on the core and the pipeline contract; the core imports
neither ``io`` nor a driver, nor at module level the simulator, viewer, plotting or CLI packages,
nor MuJoCo anywhere; the drivers ``sim`` and ``replay`` are siblings; nothing imports a private
name from another package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "uamtool"
CORE = {"geometry", "errors", "config", "model", "vision", "control", "metrics", "pipeline"}
ABOVE_IO = {"sim", "replay", "batch", "cli", "report", "viz"}
#: Third-party packages the core must not import at module level (simulator, viewer, plots, CLI).
NOT_IN_CORE = {"mujoco", "rerun", "matplotlib", "typer"}


def _imports() -> list[tuple[str, str, str]]:
    """``(importing module, imported module, imported name)`` for every uamtool import, local ones too."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        mod = ".".join(f.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "uamtool":  # from uamtool import config
                out += [(mod, "uamtool" if a.name.startswith("__") else f"uamtool.{a.name}", a.name)
                        for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "uamtool":
                out += [(mod, node.module, a.name) for a in node.names]
            elif isinstance(node, ast.Import):
                out += [(mod, a.name, "") for a in node.names if a.name.split(".")[0] == "uamtool"]
    return out


def _module_level_imports() -> list[tuple[str, str]]:
    """``(module, top-level imported package)`` for every import outside a function body, any package."""
    out = []
    for f in sorted(PACKAGE.rglob("*.py")):
        mod = ".".join(f.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
        todo: list[ast.AST] = [ast.parse(f.read_text(encoding="utf-8"))]
        while todo:
            node = todo.pop()
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue  # a local import, paid only when the function runs
            if isinstance(node, ast.Import):
                out += [(mod, a.name.split(".")[0]) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out.append((mod, node.module.split(".")[0]))
            todo.extend(ast.iter_child_nodes(node))
    return out


def _package(module: str) -> str:
    """``uamtool.io.logs.reader`` → ``io``; ``uamtool`` itself → ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


IMPORTS = _imports()
MODULE_LEVEL = _module_level_imports()


def test_the_scan_sees_the_package() -> None:
    assert ("uamtool.io.logs.emission", "uamtool.io.logs.association", "Associator") in IMPORTS
    assert ("uamtool.replay.run", "uamtool.io.rundir", "RunSink") in IMPORTS


def test_io_sits_on_the_core_and_imports_no_driver_or_output() -> None:
    bad = [(m, i) for m, i, _ in IMPORTS if _package(m) == "io" and _package(i) not in CORE | {"io", ""}]
    assert not bad, bad


@pytest.mark.parametrize("layer", sorted(CORE))
def test_the_core_imports_neither_io_nor_what_sits_above_it(layer: str) -> None:
    bad = [(m, i) for m, i, _ in IMPORTS if _package(m) == layer and _package(i) in ABOVE_IO | {"io"}]
    assert not bad, bad


def test_sim_and_replay_are_siblings() -> None:
    bad = [(m, i) for m, i, _ in IMPORTS if {_package(m), _package(i)} == {"sim", "replay"}]
    assert not bad, bad


def test_no_module_imports_another_packages_private_names() -> None:
    bad = [(m, i, n) for m, i, n in IMPORTS
           if n.startswith("_") and not n.startswith("__") and _package(i) and _package(i) != _package(m)]
    assert not bad, bad


def test_the_module_level_scan_sees_third_party_imports_and_skips_local_ones() -> None:
    assert ("uamtool.model.urdf", "pinocchio") in MODULE_LEVEL
    assert ("uamtool.sim.world", "mujoco") in MODULE_LEVEL
    assert ("uamtool.cli._common", "typer") in MODULE_LEVEL
    assert ("uamtool.cli._common", "enum") not in MODULE_LEVEL  # imported inside _metavar only


@pytest.mark.parametrize("layer", sorted(CORE))
def test_the_core_imports_no_simulator_viewer_plotting_or_cli_package(layer: str) -> None:
    bad = [(m, i) for m, i in MODULE_LEVEL if _package(m) == layer and i in NOT_IN_CORE]
    assert not bad, bad


def test_the_core_imports_no_mujoco_even_inside_a_function() -> None:
    """MuJoCo is the simulator's engine; the model reads URDF and MJCF through Pinocchio."""
    bad = []
    for f in sorted(PACKAGE.rglob("*.py")):
        mod = ".".join(f.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
        if _package(mod) not in CORE:
            continue
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
            bad += [(mod, n) for n in names if n.split(".")[0] == "mujoco"]
    assert not bad, bad
