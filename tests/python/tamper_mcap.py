#!/usr/bin/env python3
"""Copies a fleet recording with the `mcap` package, changing one torque command: robot ROBOT's
torque of tick TICK gets DELTA added to its first joint. `fleet report` must then find the
recorded states after that tick different from its re-run. With `drop-from` instead of DELTA,
robot ROBOT's torques from tick TICK on are left out (a recording that stops short).

usage: tamper_mcap.py IN.mcap OUT.mcap ROBOT TICK (DELTA | drop-from)
"""

import json
import sys

from mcap.reader import make_reader
from mcap.writer import Writer


def main() -> int:
    src, dst, robot, tick = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    drop = sys.argv[5] == "drop-from"
    delta = 0.0 if drop else float(sys.argv[5])
    changed = 0
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start()
        schemas, channels = {}, {}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0), dict(channel.metadata)
                )
            data = msg.data
            if schema is not None and schema.name == "formation/torque/v1":
                v = json.loads(data)
                if drop and v["robot"] == robot and v["tick"] >= tick:
                    changed += 1
                    continue
                if not drop and v["robot"] == robot and v["tick"] == tick:
                    v["tau"][0] += delta
                    data = json.dumps(v).encode()
                    changed += 1
            w.add_message(channels[channel.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()
    print(json.dumps({"changed": changed}))
    return 0 if changed else 1


if __name__ == "__main__":
    sys.exit(main())
