"""Rerun recordings of runs: :class:`SceneLogger` per step, :func:`from_run_dir` for finished runs.

Entity paths and timelines: ``docs/rerun.md`` (and :data:`ENTITY_PATHS`, :data:`TIMELINES`).
Importing this package does not import rerun; that happens when a logger is created.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ENTITY_PATHS", "TIMELINES", "SceneLogger", "default_blueprint", "from_run_dir"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from uamtool.viz import scene

        return getattr(scene, name)
    raise AttributeError(f"module 'uamtool.viz' has no attribute {name!r}")
