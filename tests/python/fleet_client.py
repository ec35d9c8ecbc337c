"""The one way the attack scripts (garbage.py, forged.py) open a session on a fleet: a plain
client of the unmodified eclipse-zenoh package on an explicit endpoint, multicast scouting off."""
import json

import zenoh


def putter(session, run_id):
    """session.put with the run's id as the attachment (what fleet processes require of a
    sample), or with none when run_id is None (what a stray client sends)."""
    attachment = run_id.encode() if run_id else None

    def put(key, payload):
        session.put(key, payload, attachment=attachment)

    return put


def open_client(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)
