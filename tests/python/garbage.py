#!/usr/bin/env python3
"""Sends malformed traffic on every key the fleet uses, with the unmodified Python client.

Usage: garbage.py --connect tcp/127.0.0.1:7447 --prefix fleet --robots 8 [--rounds 20] [--run-id ID]
                  [--host 1-3 --host 4-6 ...]

Puts, on every per-robot key (sensor, torque, shared, inbox) and every fleet key
(tender/schedule, sim/progress): an empty payload, one byte, random bytes of each binary
message's exact size, a valid header with NaN fields, and broken or wrong JSON. Sends queries
with garbage payloads to every queryable. With `--host`, also on each agent host's batch keys
(`host/{set}/sensor|torque|inbox|shared`): batches whose counts or lengths lie, entries of another
kind, and well-formed entries of a robot that is not the host's. Prints how many of each were sent; exits 0.
"""
import json
import os
import struct

from fleet_client import arg_parser, header, open_client, putter

# (size, kind); the inbox bundle is 40 + 12 e + 68 m bytes: one edge and one item here.
SIZES = {"sensor": (64, 1), "torque": (56, 2), "shared": (72, 3), "inbox": (120, 5)}


def payloads(kind):
    out = [b"", b"\x00", b"{", b'{"robots": "all"}', json.dumps({"version": 99, "junk": True}).encode()]
    for name, (size, k) in SIZES.items():
        out.append(os.urandom(size))
        nan = header(k) + struct.pack("<I", 1) + struct.pack("<d", float("nan")) * ((size - 8) // 8)
        out.append(nan[:size].ljust(size, b"\x00"))
        robot0 = header(k) + bytes(size - 4)
        out.append(robot0)
    # Bundles whose counts lie about the length, or claim 2^32 - 1 entries.
    head = header(5) + struct.pack("<IQQQ", 1, 0, 0, 1)
    out.append(head + struct.pack("<II", 3, 0) + bytes(12))
    out.append(head + struct.pack("<II", 0xFFFFFFFF, 0xFFFFFFFF))
    return out


def batches(kind, alien):
    """Malformed batches of `kind` (7 sensor, 8 torque, 9 bundle), and a well-formed one whose
    entry is of robot `alien`, who is not of the host."""
    head = header(kind)
    sensor = header(1) + struct.pack("<IQQd4d", alien, 1, 1, 0.001, 0.1, 0.2, 0.0, 0.0)
    torque = header(2) + struct.pack("<IQQ4d", alien, 1, 1, 5.0, 5.0, 1.0, 0.0)
    shared = header(3) + struct.pack("<IQQ6d", alien, 1, 1, *([0.0] * 6))
    entry = {7: sensor, 8: torque, 10: shared}.get(kind, sensor)
    return [
        head + struct.pack("<I", 0),
        head + struct.pack("<I", 0xFFFFFFFF),
        head + struct.pack("<II", 1, 0xFFFFFFFF),
        head + struct.pack("<II", 1, 64) + os.urandom(64),
        head + struct.pack("<II", 2, len(entry)) + entry,
        head + struct.pack("<II", 1, len(entry)) + entry,
        head + struct.pack("<II", 1, len(entry)) + entry + b"\x00",
    ]


def main():
    ap = arg_parser()
    ap.add_argument("--robots", type=int, required=True)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--host", action="append", default=[], help="an agent host's robots, as in its keys (1-3)")
    a = ap.parse_args()
    p = a.prefix
    keys = [f"{p}/tender/schedule", f"{p}/sim/progress"]
    for i in range(1, a.robots + 1):
        keys += [f"{p}/agent/{i}/{k}" for k in ("sensor", "torque", "shared", "inbox")]
    queryables = [f"{p}/tender/award", f"{p}/tender/state", f"{p}/sim/state", f"{p}/chaos/state"]
    queryables += [f"{p}/chaos/plan", f"{p}/chaos/clear"]
    queryables += [f"{p}/agent/{i}/state" for i in range(1, a.robots + 1)]
    queryables += [f"{p}/chaos/topology/{i}" for i in range(1, a.robots + 1)]
    sent = 0
    queried = 0
    with open_client(a.connect) as s:
        put = putter(s, a.run_id)
        for _ in range(a.rounds):
            for key in keys:
                for body in payloads(key):
                    put(key, body)
                    sent += 1
            for host in a.host:
                members = set()
                for part in host.split(","):
                    lo, _, hi = part.partition("-")
                    members.update(range(int(lo), int(hi or lo) + 1))
                # A robot of the fleet that is another host's.
                alien = next(i for i in range(1, a.robots + 2) if i not in members)
                for name, kind in (("sensor", 7), ("torque", 8), ("inbox", 9), ("shared", 10)):
                    for body in batches(kind, alien) + payloads(name):
                        put(f"{p}/host/{host}/{name}", body)
                        sent += 1
        for q in queryables:
            bodies = (b"", b"\xff\xfe", b"{", b'{"robots": [1], "from_s": "soon"}', b'{"robots": [1], "from_s": 1e308}',
                      b'[[fault]]\nkind = "loss"\nrate = 2', b'seed = -1', b'[[fault]]\nkind = "partition"\nagents = [0]')
            for body in bodies:
                for _ in s.get(q, payload=body, timeout=2.0):
                    pass
                queried += 1
    print(json.dumps({"puts": sent, "queries": queried}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
