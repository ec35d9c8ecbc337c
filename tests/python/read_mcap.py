#!/usr/bin/env python3
"""Reads a fleet recording with the `mcap` package (pip install mcap; installed by .ci/run),
as any third-party tool would: lists the channels with their schemas and message counts,
decodes a torque and a sensor sample (the robot's state), and prints one JSON object.

A file cut short (a recorder killed) has no summary: it is read as a stream up to the last
complete record and `truncated` says why it ended.

usage: read_mcap.py FILE.mcap
"""

import json
import sys

from mcap.stream_reader import StreamReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema


def main() -> int:
    path = sys.argv[1]
    schemas, channels, counts, ticks = {}, {}, {}, {}
    metadata, attachments = {}, []
    torque = sensor = None
    truncated = None
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    attachments.append(record.name)
                elif isinstance(record, Message):
                    ch = channels[record.channel_id]
                    counts[ch.id] = counts.get(ch.id, 0) + 1
                    schema = schemas[ch.schema_id].name if ch.schema_id else ""
                    if schema in ("formation/sensor/v1", "formation/torque/v1"):
                        msg = json.loads(record.data)
                        # every tick of every robot once: the recorder's promise in lockstep
                        ticks.setdefault(ch.topic, []).append(msg["tick"])
                        if schema == "formation/torque/v1" and torque is None:
                            torque = msg
                        if schema == "formation/sensor/v1" and sensor is None:
                            sensor = msg
        except Exception as e:  # noqa: BLE001 - a truncated stream ends with an error
            truncated = f"{type(e).__name__}: {e}"
    out = {
        "channels": [
            {
                "topic": ch.topic,
                "encoding": ch.message_encoding,
                "schema": schemas[ch.schema_id].name if ch.schema_id else None,
                "schema_encoding": schemas[ch.schema_id].encoding if ch.schema_id else None,
                "messages": counts.get(ch.id, 0),
            }
            for ch in channels.values()
        ],
        "ticks": {topic: {"count": len(t), "distinct": len(set(t)), "min": min(t), "max": max(t)} for topic, t in ticks.items()},
        "torque": torque,
        "sensor": sensor,
        "metadata": metadata,
        "attachments": attachments,
        "truncated": truncated,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
