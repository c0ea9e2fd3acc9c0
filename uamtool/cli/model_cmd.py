"""``uamtool model``: show a vehicle description, its arm chain and its kinematics at q_initial; export it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from uamtool.cli._common import reports_errors

if TYPE_CHECKING:
    from uamtool.model.description import VehicleDescription


def register(app: typer.Typer) -> None:
    app.command("model")(model)


@reports_errors
def model(
    vehicle: Annotated[str, typer.Argument(help="Built-in vehicle name or a description TOML file.")] = "section6-quadrotor",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    urdf_out: Annotated[Path | None, typer.Option("--urdf-out", help="Write the vehicle as URDF (for RViz, or as "
                                                  "the urdf of another description).")] = None,
    mjcf_out: Annotated[Path | None, typer.Option("--mjcf-out", help="Write the simulator's MuJoCo world (its assets "
                                                  "beside it), for python -m mujoco.viewer.")] = None,
) -> None:
    """Validate a vehicle description and print its mass, arm chain and kinematics at q_initial."""
    # imported here: Pinocchio and numpy are a start-up cost the CLI's --help does not pay
    import numpy as np

    from uamtool.model import UamModel, UamState

    m = UamModel.from_file(vehicle)
    d = m.description
    arm = d.arm
    state = UamState(position=[0, 0, 0], rpy=[0, 0, 0], q=m.q_initial)
    cog = m.arm_cog(state)
    chain = [{"joint": ln.joint, "body": ln.body, "axis": ln.axis.round(6).tolist(),
              "limits_deg": [round(float(np.degrees(ln.q_low)), 3), round(float(np.degrees(ln.q_high)), 3)],
              "max_rate_rad_s": ln.max_rate, "mass_kg": ln.mass} for ln in arm.links]
    out: dict[str, Any] = {
        "name": d.name,
        "source": d.source,
        "arm_from": "dh" if arm.dh is not None else "robot file",
        "total_mass_kg": d.total_mass,
        "arm_mass_kg": m.arm_mass,
        "dof": m.dof,
        "rotors": d.rotors.count,
        "chain": chain,
        "reach_m": arm.reach,
        "q_initial_deg": np.degrees(m.q_initial).round(3).tolist(),
        "T_body_ee_initial": m.end_effector_pose(state).round(6).tolist(),
        "arm_cog_body_m": cog.body.round(6).tolist(),
        "arm_cog_horizontal_offset_m": float(np.linalg.norm(cog.body[:2])),
        "vehicle_cog_body_m": (cog.body * m.arm_mass / d.total_mass).round(6).tolist(),
        "camera_rate_hz": d.camera.rate_hz,
        "objects": {k: [mk.id for mk in o.markers] for k, o in d.objects.items()},
    }
    written = []
    if urdf_out is not None:
        write_urdf_file(d, urdf_out)
        written.append(str(urdf_out))
    if mjcf_out is not None:
        write_mjcf_file(d, mjcf_out)
        written.append(str(mjcf_out))
    if written:
        out["written"] = written
    if as_json:
        print(json.dumps(out, indent=2))
        return
    for k, v in out.items():
        if k == "chain":
            print(f"{'chain':30s} {'joint':18s} {'body':14s} {'limits (deg)':>18s} {'rate':>6s} {'mass':>6s}")
            for c in v:
                lim = f"[{c['limits_deg'][0]:g}, {c['limits_deg'][1]:g}]"
                print(f"{'':30s} {c['joint']:18s} {c['body']:14s} {lim:>18s} {c['max_rate_rad_s']:6.2f} "
                      f"{c['mass_kg']:6.3f}")
        else:
            print(f"{k:30s} {v}")


def write_urdf_file(desc: VehicleDescription, path: Path) -> None:
    """Write ``desc`` as URDF to ``path`` atomically."""
    from uamtool.io.files import atomic_write
    from uamtool.model.urdf import write_urdf

    text, _ = write_urdf(desc)
    with atomic_write(path, encoding="utf-8") as f:
        f.write(text)


def write_mjcf_file(desc: VehicleDescription, path: Path) -> None:
    """Write the simulator's world of ``desc`` (no objects placed) to ``path``, its assets beside it, atomically."""
    from uamtool.io.files import atomic_write
    from uamtool.sim.world import build_world

    world = build_world(desc, {})
    for name, data in world.assets.items():
        with atomic_write(path.parent / name, "wb") as f:
            f.write(data)
    with atomic_write(path, encoding="utf-8") as f:
        f.write(world.xml)
