"""Reading user input files for the drivers: images and text, with errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2

from uamtool.errors import InputError

__all__ = ["IMAGE_SUFFIXES", "read_image", "read_text"]

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp"}


def read_image(path: Path) -> Any:
    """Read an image file as uint8 gray, or raise an InputError naming the file."""
    if not path.is_file():
        raise InputError(f"{path}: no such image file")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"{path}: cannot read the image (not an image file, or a format OpenCV cannot decode)")
    return img


def read_text(path: Path, what: str) -> str:
    """A UTF-8 text file's content, or raise an InputError naming the file and ``what`` it is."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read {what} ({exc})") from None
