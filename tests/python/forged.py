#!/usr/bin/env python3
"""Sends well-formed but forged messages to a running fleet, with the unmodified Python client.

Usage: forged.py --connect tcp/127.0.0.1:7447 --prefix fleet --ticks 8000 [--rounds 5] [--run-id ID]

Each of them decodes, and each was once accepted and poisoned a run for good:
  - a sensor sample for robot 3 with tick = the horizon (froze the agent: every genuine
    sample looked stale);
  - shared data of robot 2 with seq 2^62 and tick 10^12 (used by its neighbours forever);
  - bundles to robot 4: topology version 2^62 with weights 1000, the right table with data
    of tick 10^12, both for a tick just ahead of the run;
  - a sim/progress with t = 1e300 (made the tender-service refuse every award);
  - a brake command (`formation/brake/v1`) for robot 5 for the tick under way: in lockstep
    the plant waits for the torque and ignores it (counted), in real time it would brake the
    robot until its agent's next torque (an access-control matter: `--secure`).
Prints what it sent as JSON; exits 0, or 2 when the run does not answer on sim/state.
"""
import json
import struct
import sys

from fleet_client import arg_parser, header, open_client, putter

def sensor(robot, tick):
    return header(1) + struct.pack("<IQQd", robot, tick, tick, 0.0) + struct.pack("<4d", 0.1, 0.2, 0.0, 0.0)


def shared(robot, tick, seq):
    return header(3) + struct.pack("<IQQ", robot, tick, seq) + struct.pack("<6d", *([0.5] * 6))


def bundle(to, tick, version, edges, items):
    out = header(5) + struct.pack("<IQQQII", to, tick, 1, version, len(edges), len(items))
    for frm, w in edges:
        out += struct.pack("<Id", frm, w)
    for frm, t, seq in items:
        out += struct.pack("<IQQ", frm, t, seq) + struct.pack("<6d", *([0.5] * 6))
    return out


def brake(robot, tick, seq, age_s):
    return header(6) + struct.pack("<IQQd", robot, tick, seq, age_s)


def main():
    ap = arg_parser()
    ap.add_argument("--ticks", type=int, required=True)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    p = a.prefix
    sent = {"sensor": 0, "shared": 0, "bundle": 0, "progress": 0, "brake": 0}
    with open_client(a.connect) as s:
        put = putter(s, a.run_id)
        # Robot 4's real in-neighbour table, from the proxy.
        table = []
        for r in s.get(f"{p}/chaos/topology/4", timeout=3.0):
            table = [(e["from"], e["weight"]) for e in json.loads(r.ok.payload.to_string())[0]["edges"]]
        for _ in range(a.rounds):
            now = None
            for r in s.get(f"{p}/sim/state", timeout=3.0):
                now = json.loads(r.ok.payload.to_string())["tick"]
            if now is None:
                # The forgeries below are aimed at the ticks under way: without the run's
                # tick they would hit nothing, and the test would check nothing.
                print("no reply on sim/state: is the run still going?", file=sys.stderr)
                return 2
            put(f"{p}/agent/3/sensor", sensor(3, a.ticks))
            sent["sensor"] += 1
            put(f"{p}/agent/2/shared", shared(2, 10**12, 2**62))
            sent["shared"] += 1
            heavy = [(j, 1000.0) for j, _ in table]
            for tick in range(now + 2, now + 6):
                put(f"{p}/agent/4/inbox", bundle(4, tick, 2**62, heavy, []))
                put(f"{p}/agent/4/inbox", bundle(4, tick, 1, table, [(table[0][0], 10**12, 10**12)]))
                sent["bundle"] += 2
            progress = {"tick": 0, "t_s": 1e300, "horizon_s": 1e300, "done": False, "seq": 2**40}
            put(f"{p}/sim/progress", json.dumps(progress).encode())
            sent["progress"] += 1
            put(f"{p}/agent/5/torque", brake(5, now, 2**40, 0.5))
            sent["brake"] += 1
    print(json.dumps(sent))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
