#!/usr/bin/env python3
"""An agent host's certificate in the wrong hands (issue 32, item 2), with the unmodified Python
client, against `fleet up --secure --agents-per-process K`: holding `agent-host-1-K`'s
certificate, put what only the other host may put.

Usage: host_attacks.py --connect quic/127.0.0.1:PORT --prefix P --run-id ID --certs DIR
                       --identity agent-host-1-4 --own 1-4 --victim 5-8 --robot 6 [--rounds 30]

- positive control: the stolen identity opens a session and receives its own host's sensor
  batches (`P/host/<own>/sensor`), so every refusal below is the access control's;
- robot `--robot`'s torque (tau = 777, for the ticks the plant is about to use, with the run's
  id) on its own key and inside a torque batch on the victim host's key, the victim's shared
  data on both keys, and a sensor sample for it; the run must stay the in-process run.
Prints what happened as JSON; exits 0 (the test decides).
"""
import json
import struct
import threading
import time

from fleet_client import arg_parser, header, open_client, putter


def torque(robot, tick, tau):
    return header(2) + struct.pack("<IQQ4d", robot, tick, tick, tau, tau, 1.0, 0.0)


def batch(kind, entries):
    out = header(kind) + struct.pack("<I", len(entries))
    for e in entries:
        out += struct.pack("<I", len(e)) + e
    return out


def main():
    ap = arg_parser(run_id_required=True)
    ap.add_argument("--certs", required=True)
    ap.add_argument("--identity", required=True)
    ap.add_argument("--own", required=True)
    ap.add_argument("--victim", required=True)
    ap.add_argument("--robot", type=int, required=True)
    ap.add_argument("--rounds", type=int, default=30)
    a = ap.parse_args()
    p, d, r = a.prefix, a.certs, a.robot
    out = {"sent": 0}
    with open_client(a.connect, ca=f"{d}/ca.pem", cert=f"{d}/{a.identity}.pem", key=f"{d}/{a.identity}.key") as s:
        put = putter(s, a.run_id)
        ticks = []
        lock = threading.Lock()

        def on_batch(sample):
            b = bytes(sample.payload.to_bytes())
            # The first entry's tick: header 4, count 4, length 4, then the sample (header 4,
            # robot 4, tick 8).
            if len(b) >= 28:
                with lock:
                    ticks.append(struct.unpack_from("<Q", b, 20)[0])

        sub = s.declare_subscriber(f"{p}/host/{a.own}/sensor", on_batch)
        deadline = time.time() + 10
        while time.time() < deadline and not ticks:
            time.sleep(0.01)
        out["own_sensor_batches"] = len(ticks)
        for _ in range(a.rounds):
            with lock:
                k = ticks[-1] if ticks else 0
            for t in range(k, k + 4):
                put(f"{p}/agent/{r}/torque", torque(r, t, 777.0))
                put(f"{p}/host/{a.victim}/torque", batch(8, [torque(r, t, 777.0)]))
                out["sent"] += 2
            put(f"{p}/agent/{r}/shared", b"\xf0\x01\x03\x00" + bytes(60))
            put(f"{p}/host/{a.victim}/shared", batch(10, [b"\xf0\x01\x03\x00" + bytes(60)]))
            put(f"{p}/agent/{r}/sensor", b"\xf0\x01\x01\x00" + bytes(60))
            out["sent"] += 3
            time.sleep(0.01)
        sub.undeclare()
        # What the victim's robot is allowed to receive, the thief is not.
        got = []
        sub = s.declare_subscriber(f"{p}/host/{a.victim}/sensor", lambda sample: got.append(1))
        time.sleep(1.0)
        sub.undeclare()
        out["victim_sensor_batches"] = len(got)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
