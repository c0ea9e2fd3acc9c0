"""``uamtool detect``: find ArUco/AprilTag markers in images and print their ids and corners."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from uamtool.cli._common import reports_errors



def register(app: typer.Typer) -> None:
    app.command("detect")(detect)


@reports_errors
def detect(
    images: Annotated[list[Path], typer.Argument(help="Image files.")],
    dictionary: Annotated[str, typer.Option("--dict", help="Predefined dictionary, e.g. DICT_4X4_50, "
                                            "DICT_6X6_250, DICT_APRILTAG_36h11.")] = "DICT_4X4_50",
    dict_file: Annotated[Path | None, typer.Option("--dict-file", help="Custom dictionary in OpenCV YAML "
                                                   "(nmarkers, markersize, marker_i).")] = None,
    refinement: Annotated[str, typer.Option("--refine", help="Corner refinement: subpix, none, contour, "
                                            "apriltag.")] = "subpix",
    camera: Annotated[Path | None, typer.Option("--camera", help="Intrinsics YAML (camera_info or OpenCV): "
                                                "with --size, also print each marker's pose.")] = None,
    size: Annotated[float | None, typer.Option("--size", help="Marker side (m), for the poses.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Detect markers in IMAGE... and print, per image, each marker's id and its four corners (px).

    With --camera and --size, each marker's pose T_cam_marker (eqs. 2-3 with the marker as the
    object; corners re-measured on its edges) is printed too: translation (m), rotation vector
    (rad, OpenCV's rvec) and roll-pitch-yaw (deg), with ``ambiguous`` when the planar pose cannot be
    told from its mirror solution. --json adds translation_m, rotation_vector_rad, rpy_deg and the
    4x4 T_cam_marker.
    """
    from uamtool.io.inputs import read_image, read_text

    from uamtool.errors import InputError
    from uamtool.vision.markers import MarkerDetector, dictionary_from_yaml

    if dict_file is not None:
        d: Any = dictionary_from_yaml(read_text(dict_file, "dictionary file"), str(dict_file))
        dict_name = str(dict_file)
    else:
        d = dictionary
        dict_name = dictionary
    detector = MarkerDetector(d, refinement)
    if (camera is None) != (size is None):
        raise InputError("marker poses need both --camera and --size")
    if size is not None and not size > 0:
        raise InputError(f"--size must be > 0 (the marker side in m), got {size}")
    cam = None
    if camera is not None:
        from uamtool.vision import PinholeCamera

        cam = PinholeCamera.from_yaml(read_text(camera, "camera calibration"), str(camera))
    loaded = [(p, read_image(p)) for p in images]  # every file is checked before any output
    results = []
    for path, img in loaded:
        dets = detector.detect(img)
        markers = dets.to_dict()
        if cam is not None and size is not None:
            _add_poses(markers, dets, img, cam, size)
        results.append({"image": str(path), "width": int(img.shape[1]), "height": int(img.shape[0]),
                        "n_markers": len(dets), "markers": markers})
    if as_json:
        print(json.dumps({"dictionary": dict_name, "refinement": refinement, "images": results}, indent=2))
        return
    for r in results:
        print(f"{r['image']}: {r['n_markers']} marker(s)")
        for m in r["markers"]:
            corners = " ".join(f"({u:.2f},{v:.2f})" for u, v in m["corners"])
            print(f"  id {m['id']:>4}  {corners}")
            if "T_cam_marker" in m:
                t, r, a = m["translation_m"], m["rotation_vector_rad"], m["rpy_deg"]
                flag = "" if m["pose_ok"] else f"  ({m['pose_reason']})"
                print(f"           t_cam_marker = ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, "
                      f"rvec = ({r[0]:.4f}, {r[1]:.4f}, {r[2]:.4f}) rad, "
                      f"rpy = ({a[0]:.2f}, {a[1]:.2f}, {a[2]:.2f}) deg{flag}")


def _add_poses(markers: list[dict[str, Any]], dets: Any, img: Any, cam: Any, size: float) -> None:
    """Single-marker pose of every detection (the marker frame is the object frame).

    Adds ``T_cam_marker`` (4x4), ``translation_m``, ``rotation_vector_rad`` (OpenCV's rvec, axis times
    angle) and ``rpy_deg`` (roll, pitch, yaw of ``R = Rz Ry Rx``, docs/math.md S.1.2) to each marker.
    """
    import cv2
    import numpy as np

    from uamtool.geometry import matrix_to_rpy
    from uamtool.vision import ObjectModel
    from uamtool.vision.markers import MarkerDetections
    from uamtool.vision.pose import estimate_object_pose

    for m, marker_id, corners in zip(markers, dets.ids, dets.corners):
        model = ObjectModel.single_marker(int(marker_id), size)
        pose = estimate_object_pose(model, cam, MarkerDetections.from_arrays([marker_id], corners[None]), image=img)
        T = np.asarray(pose.T_cam_obj, dtype=float)
        m["T_cam_marker"] = [[round(float(v), 6) for v in row] for row in T]
        m["translation_m"] = [round(float(v), 6) for v in T[:3, 3]]
        m["rotation_vector_rad"] = [round(float(v), 6) for v in cv2.Rodrigues(T[:3, :3])[0].reshape(3)]
        m["rpy_deg"] = [round(float(v), 4) for v in np.degrees(matrix_to_rpy(T[:3, :3]))]
        m["pose_ok"] = pose.ok
        m["pose_reason"] = pose.reason
        m["rms_px"] = None if pose.rms_px != pose.rms_px else round(pose.rms_px, 4)
