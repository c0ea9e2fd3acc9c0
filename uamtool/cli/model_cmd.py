"""``uamtool model``: show a vehicle description and its kinematics at the initial configuration."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from uamtool.cli._common import reports_errors


def register(app: typer.Typer) -> None:
    app.command("model")(model)


@reports_errors
def model(
    vehicle: Annotated[str, typer.Argument(help="Built-in vehicle name or a description TOML file.")] = "section6-quadrotor",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Validate a vehicle description and print its mass, arm and kinematics at q_initial."""
    import numpy as np

    from uamtool.model import UamModel, UamState

    m = UamModel.from_file(vehicle)
    d = m.description
    state = UamState(position=[0, 0, 0], rpy=[0, 0, 0], q=m.q_initial)
    cog = m.arm_cog(state)
    out = {
        "name": d.name,
        "source": d.source,
        "total_mass_kg": d.total_mass,
        "arm_mass_kg": m.arm_mass,
        "dof": m.dof,
        "rotors": d.rotors.count,
        "q_initial_deg": np.degrees(m.q_initial).round(3).tolist(),
        "T_body_ee_initial": m.end_effector_pose(state).round(6).tolist(),
        "arm_cog_body_m": cog.body.round(6).tolist(),
        "arm_cog_horizontal_offset_m": float(np.linalg.norm(cog.body[:2])),
        "camera_rate_hz": d.camera.rate_hz,
        "objects": {k: [mk.id for mk in o.markers] for k, o in d.objects.items()},
    }
    if as_json:
        print(json.dumps(out, indent=2))
        return
    for k, v in out.items():
        print(f"{k:30s} {v}")
