"""The one way the attack scripts (garbage.py, forged.py) open a session on a fleet: a plain
client of the unmodified eclipse-zenoh package on an explicit endpoint, multicast scouting off."""
import argparse
import json
import struct

import zenoh


def header(kind):
    """The fleet's binary header [0xF0, version 1, kind, 0] (docs/fleet.md "Key expressions")."""
    return struct.pack("<4B", 0xF0, 1, kind, 0)


def arg_parser(run_id_required=False):
    """The flags every attack script takes: --connect, --prefix, --run-id."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--prefix", default="fleet")
    ap.add_argument("--run-id", default=None, required=run_id_required,
                    help="attach the run's id (default: none, i.e. stray traffic)")
    return ap


def putter(session, run_id):
    """session.put with the run's id as the attachment (what fleet processes require of a
    sample), or with none when run_id is None (what a stray client sends)."""
    attachment = run_id.encode() if run_id else None

    def put(key, payload):
        session.put(key, payload, attachment=attachment)

    return put


def open_client(endpoint, ca=None, cert=None, key=None):
    """A client session; for a secure fleet (quic/ endpoint) with `ca` (the CA it trusts) and,
    for mutual TLS, the certificate and key it presents."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    tls = "transport/link/tls/"
    if ca:
        conf.insert_json5(tls + "root_ca_certificate", json.dumps(str(ca)))
    if cert:
        conf.insert_json5(tls + "connect_certificate", json.dumps(str(cert)))
        conf.insert_json5(tls + "connect_private_key", json.dumps(str(key)))
        conf.insert_json5(tls + "enable_mtls", "true")
    return zenoh.open(conf)
