"""Marker detection on real third-party images with published reference detections (recorded with the data in UAMTOOL_EXTERNAL_DATA)."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest
from ruamel.yaml import YAML

from uamtool.errors import InputError
from uamtool.vision import MarkerDetector, PinholeCamera, dictionary_from_yaml, get_dictionary


def _gold(external, image):
    doc = YAML(typ="safe").load((external / "opencv_contrib_aruco" / "reference_gold_corners.yaml").read_text())
    return {int(k): np.array(v, float).reshape(4, 2) for k, v in doc[image]["corners"].items()}


@pytest.mark.parametrize("refinement", ["none", "subpix"])
def test_aruco_tutorial_single_markers_match_opencv_gold_corners(external, refinement):
    """CV_ArucoTutorial.can_find_singlemarkersoriginal: 6 DICT_6X6_250 markers, every corner within 1 px."""
    gold = _gold(external, "singlemarkersoriginal.jpg")
    img = cv2.imread(str(external / "opencv_contrib_aruco" / "singlemarkersoriginal.jpg"))
    dets = MarkerDetector("DICT_6X6_250", refinement).detect(img)
    assert sorted(dets.ids.tolist()) == sorted(gold)
    for marker_id, corners in zip(dets.ids, dets.corners):
        assert np.abs(corners - gold[int(marker_id)]).max() <= 1.0


def test_aruco_tutorial_grid_board_with_custom_dictionary_matches_gold(external):
    """CV_ArucoTutorial.can_find_gboriginal: custom tutorial_dict.yml, 35 markers, corners within 1 px."""
    gold = _gold(external, "gboriginal.png")
    d = dictionary_from_yaml((external / "opencv_contrib_aruco" / "tutorial_dict.yml").read_text(), "tutorial_dict.yml")
    assert d.bytesList.shape[0] == 35 and d.markerSize == 6
    dets = MarkerDetector(d, "none").detect(cv2.imread(str(external / "opencv_contrib_aruco" / "gboriginal.png")))
    assert sorted(dets.ids.tolist()) == list(range(35))
    for marker_id, corners in zip(dets.ids, dets.corners):
        assert np.abs(corners - gold[int(marker_id)]).max() <= 1.0 + 1e-6


def _apriltag_expected(external):
    rows = []
    for line in (external / "apriltag" / "33369213973_9d9bb4cc96_c.txt").read_text().splitlines():
        nums = [float(v) for v in re.findall(r"[-\d.]+", line)]
        if nums:
            rows.append((int(nums[0]), np.array(nums[1:9]).reshape(4, 2)))
    return rows


def test_apriltag_36h11_detections_match_libapriltag_expected_corners(external):
    """DICT_APRILTAG_36h11: every detection is one of apriltag's expected tags (corners within 1 px,
    up to the corner order); OpenCV's recall is lower than libapriltag's (8 of 12 documented)."""
    expected = _apriltag_expected(external)
    assert len(expected) == 12
    img = cv2.imread(str(external / "apriltag" / "33369213973_9d9bb4cc96_c.jpg"), cv2.IMREAD_GRAYSCALE)
    dets = MarkerDetector("DICT_APRILTAG_36h11", "apriltag").detect(img)
    assert len(dets) >= 8 and set(dets.ids.tolist()) == {0}
    for corners in dets.corners:
        # libapriltag lists the corners in the opposite winding: compare up to order and direction
        best = min(np.abs(np.roll(cc, s, axis=0) - corners).max()
                   for _, c in expected for cc in (c, c[::-1]) for s in range(4))
        assert best <= 1.0


def test_raspberry_pi_bag_gives_marker_1_at_the_reference_corners(external):
    """fiducials/aruco_marker.bag: CompressedImage (1280x720) + CameraInfo; DICT_5X5_1000 id 1 near
    (722,304) (796,306) (794,380) (720,379) (rostest detect_board.xml; +-2 px for its checker's bug)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    image, info = None, None
    with AnyReader([external / "fiducials" / "aruco_marker.bag"],
                   default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == "sensor_msgs/msg/CompressedImage":
                image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_GRAYSCALE)
            elif conn.msgtype == "sensor_msgs/msg/CameraInfo":
                info = msg
    assert image is not None and image.shape == (720, 1280)
    cam = PinholeCamera.from_camera_info(info)
    assert cam.fx == pytest.approx(1276.704618338571) and cam.name == "raspicam"
    dets = MarkerDetector("DICT_5X5_1000").detect(image)
    assert dets.ids.tolist() == [1]
    ref = np.array([[722, 304], [796, 306], [794, 380], [720, 379]], float)
    assert np.abs(dets.corners[0] - ref).max() <= 2.0


def test_dictionary_names_and_bad_dictionary_files():
    assert get_dictionary("4x4_50").bytesList.shape[0] == 50
    assert get_dictionary("DICT_APRILTAG_36h11").markerSize == 6
    with pytest.raises(InputError, match="unknown marker dictionary 'DICT_9X9_1'"):
        get_dictionary("DICT_9X9_1")
    with pytest.raises(InputError, match="d.yml: not a marker dictionary"):
        dictionary_from_yaml("%YAML:1.0\nfoo: 1\n", "d.yml")
    with pytest.raises(InputError, match="d.yml: marker_1 must be a string of 16 bits"):
        dictionary_from_yaml('%YAML:1.0\nnmarkers: 2\nmarkersize: 4\nmarker_0: "1010101010101010"\n'
                             'marker_1: "10x0"\n', "d.yml")
