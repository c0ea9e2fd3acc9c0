"""Copy a ROS 2 log (e.g. ``recording.mcap``) to a ROS 1 ``.bag`` or a ROS 2 sqlite3/MCAP bag folder.

Streaming, with rosbags only: ROS 1 connections use the ROS 1 Noetic
typestore (its msgdefs and md5 sums carry ``Header.seq``) and messages are converted with
``cdr_to_ros1``; rosbag2 writers are opened with an explicit ``version=``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from uamtool.errors import LogError
from uamtool.io.files import atomic_path

__all__ = ["convert_log"]

FORMATS = ("ros1", "sqlite3", "mcap")


def convert_log(src: str | Path, dst: str | Path, fmt: str, *, compression: str = "none",
                chunk_bytes: int | None = None) -> Path:
    """Write every message of the ROS 2 log ``src`` to ``dst`` in format ``fmt``.

    Args:
        src: A ROS 2 log (bare ``.mcap``/``.db3`` or bag folder) with ROS 2 Humble types.
        dst: The ``.bag`` file (``fmt="ros1"``) or the bag folder to create (``"sqlite3"``, ``"mcap"``).
        fmt: ``"ros1"``, ``"sqlite3"`` or ``"mcap"``.
        compression: ROS 1 chunk compression ``"none"``, ``"bz2"`` or ``"lz4"``.
        chunk_bytes: ROS 1 chunk size threshold (default: rosbags' 1 MiB).

    Returns:
        ``dst``.

    Raises:
        LogError: ``src`` cannot be read, or ``dst`` exists.
    """
    src, dst = Path(src), Path(dst)
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, got {fmt!r}")
    if dst.exists():
        raise LogError(f"{dst}: exists; convert_log does not overwrite")
    ts2 = get_typestore(Stores.ROS2_HUMBLE)
    try:
        with AnyReader([src], default_typestore=ts2) as reader:
            if fmt == "ros1":
                ts1 = get_typestore(Stores.ROS1_NOETIC)
                # ROS 2-only types (e.g. tf2_msgs/msg/TFMessage) are added from the log's own definitions.
                missing = {n: d for n, d in reader.typestore.fielddefs.items() if n not in ts1.fielddefs}
                if missing:
                    ts1.register(missing)
                with atomic_path(dst) as tmp:
                    tmp.unlink()
                    w1 = Writer1(tmp)
                    if chunk_bytes is not None:
                        w1.chunk_threshold = int(chunk_bytes)
                    if compression != "none":
                        w1.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
                    with w1:
                        conns1 = {c.id: w1.add_connection(c.topic, c.msgtype, typestore=ts1) for c in reader.connections}
                        for c, t, raw in reader.messages():
                            w1.write(conns1[c.id], t, reader.typestore.cdr_to_ros1(raw, c.msgtype))
                return dst

            plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
            tmpdir = dst.with_name(f".{dst.name}.part")
            if tmpdir.exists():
                shutil.rmtree(tmpdir)
            try:
                with Writer(tmpdir, version=9, storage_plugin=plugin) as w2:
                    conns2 = {c.id: w2.add_connection(c.topic, c.msgtype, typestore=reader.typestore)
                              for c in reader.connections}
                    for c, t, raw in reader.messages():
                        w2.write(conns2[c.id], t, raw)
                # rosbag2 names the storage file after its folder: rename both.
                for f in tmpdir.iterdir():
                    if f.stem == tmpdir.name:
                        f.rename(tmpdir / f"{dst.name}{f.suffix}")
                meta = tmpdir / "metadata.yaml"
                meta.write_text(meta.read_text(encoding="utf-8").replace(tmpdir.name, dst.name), encoding="utf-8")
                tmpdir.rename(dst)
            finally:
                if tmpdir.exists():
                    shutil.rmtree(tmpdir)
            return dst
    except AnyReaderError as exc:
        raise LogError(f"{src}: cannot read: {exc}") from None
