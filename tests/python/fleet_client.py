"""The one way the attack scripts (garbage.py, forged.py) open a session on a fleet: a plain
client of the unmodified eclipse-zenoh package on an explicit endpoint, multicast scouting off."""
import json

import zenoh


def open_client(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)
