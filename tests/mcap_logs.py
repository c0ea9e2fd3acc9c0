"""A recorded MCAP log made longer for the tests that must stop a replay midway or need many frames."""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer


def looped_log(src: Path, dst: Path, copies: int) -> None:
    """``src``'s messages ``copies`` times one after the other, log and publish times shifted by the log's span
    (header stamps left as recorded: topic maps on log time replay it as one long flight)."""
    with open(src, "rb") as fin:
        msgs = list(make_reader(fin).iter_messages(log_time_order=True))
    span = msgs[-1][2].log_time - msgs[0][2].log_time + 10_000_000
    with open(dst, "wb") as fout:
        w = Writer(fout)
        w.start(profile="ros2", library="tests")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for k in range(copies):
            for schema, channel, m in msgs:
                if schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                if channel.id not in channels:
                    channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                              schemas[schema.id], channel.metadata)
                w.add_message(channels[channel.id], m.log_time + k * span, m.data, m.publish_time + k * span)
        w.finish()
