"""Reading user input files for the drivers: images and text, with errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2

from uamtool.errors import InputError

__all__ = ["IMAGE_SUFFIXES", "MAX_PIXELS", "check_image_size", "read_image", "read_text"]

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp"}

#: The largest image (width x height) uamtool processes by default: 4096 x 4096. Marker detection on
#: a larger one takes tens of seconds and gigabytes per frame; ``--max-pixels`` raises the limit.
MAX_PIXELS = 4096 * 4096


def check_image_size(shape: tuple[int, ...], max_pixels: int | None, where: str,
                     hint: str = "pass --max-pixels to raise it") -> None:
    """Refuse an image of ``shape`` (H, W[, C]) with more than ``max_pixels`` pixels (None: :data:`MAX_PIXELS`).

    Raises:
        InputError: naming ``where`` the image comes from, its size, the limit and ``hint``.
    """
    limit = MAX_PIXELS if max_pixels is None else int(max_pixels)
    if len(shape) < 2:
        return
    h, w = int(shape[0]), int(shape[1])
    if h * w > limit:
        raise InputError(f"{where}: image is {w}x{h} = {w * h:,} pixels, more than the limit of {limit:,} ({hint})")


def read_image(path: Path, max_pixels: int | None = None) -> Any:
    """Read an image file as uint8 gray, or raise an InputError naming the file.

    Images with more than ``max_pixels`` pixels (default :data:`MAX_PIXELS`) are refused.
    """
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"{path}: cannot read the image (not an image file, or a format OpenCV cannot decode)")
    check_image_size(img.shape, max_pixels, str(path), hint="detection on it would take minutes; scale it down")
    return img


def read_text(path: Path, what: str) -> str:
    """A UTF-8 text file's content, or raise an InputError naming the file and ``what`` it is."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read {what} ({exc})") from None
