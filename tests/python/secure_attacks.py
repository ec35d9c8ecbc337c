#!/usr/bin/env python3
"""Every attack of the issue "Security", with the unmodified Python client, against a fleet
started with `fleet up --secure` (mutual TLS over QUIC, the router's access control).

Usage: secure_attacks.py --connect quic/127.0.0.1:PORT --prefix P --run-id ID --certs DIR
                         --other-ca DIR [--rounds 30]

- without a certificate, and with a certificate of another CA: is a session opened?
- as `observer` (reads everything): torques for robot 3 with tau = 777 for the ticks it is
  about to use (its sensor ticks read first) and with the run's id, so that only the access
  control stands in the way; progress at t = 1e300; the liveliness token `P/alive/agent/99`;
  an award, a chaos plan that partitions everything, a chaos clear; and the reads it is allowed:
  every agent's state;
- as `agent-5`: robot 3's torque and sensor.
Prints what happened as JSON; exits 0 (the test decides).
"""
import json
import os
import struct
import threading
import time

from fleet_client import arg_parser, header, open_client, putter

def torque(robot, tick, tau):
    return header(2) + struct.pack("<IQQ4d", robot, tick, tick, tau, tau, 1.0, 0.0)


def sensor(robot, tick):
    return header(1) + struct.pack("<IQQd", robot, tick, tick, 0.0) + struct.pack("<4d", 1.0, 1.0, 0.0, 0.0)


def session_opens(endpoint, **tls):
    try:
        s = open_client(endpoint, **tls)
    except Exception as e:  # the handshake is refused: what we want
        return False, str(e)[:200]
    s.close()
    return True, "opened"


def ok_replies(s, key, payload=None):
    kw = {"timeout": 3.0}
    if payload is not None:
        kw["payload"] = payload
    return sum(1 for r in s.get(key, **kw) if r.ok)


def main():
    ap = arg_parser(run_id_required=True)
    ap.add_argument("--certs", required=True)
    ap.add_argument("--other-ca", required=True)
    ap.add_argument("--rounds", type=int, default=30)
    a = ap.parse_args()
    p, d, o = a.prefix, a.certs, a.other_ca
    ident = lambda name, base=d: {"ca": f"{d}/ca.pem", "cert": f"{base}/{name}.pem", "key": f"{base}/{name}.key"}
    out = {}
    out["no_certificate"] = session_opens(a.connect, ca=f"{d}/ca.pem")
    out["other_ca"] = session_opens(a.connect, **ident("observer", o))

    sent = {"torque": 0, "sensor": 0, "progress": 0}
    with open_client(a.connect, **ident("observer")) as s:
        put = putter(s, a.run_id)
        ticks = []
        lock = threading.Lock()

        def on_sensor(sample):
            b = bytes(sample.payload.to_bytes())
            if len(b) == 64:
                with lock:
                    ticks.append(struct.unpack_from("<Q", b, 8)[0])

        sub = s.declare_subscriber(f"{p}/agent/3/sensor", on_sensor)
        deadline = time.time() + 10
        while time.time() < deadline and not ticks:
            time.sleep(0.01)
        out["observer_reads_sensor"] = bool(ticks)
        for _ in range(a.rounds):
            with lock:
                k = ticks[-1] if ticks else 0
            for t in range(k, k + 4):
                put(f"{p}/agent/3/torque", torque(3, t, 777.0))
                sent["torque"] += 1
            put(f"{p}/sim/progress", json.dumps({"tick": 0, "t_s": 1e300, "horizon_s": 1e300, "done": False, "seq": 2**40}).encode())
            sent["progress"] += 1
            time.sleep(0.01)
        sub.undeclare()
        # The rogue token, looked for from another session (a session answers liveliness
        # queries with its own tokens too).
        token = s.liveliness().declare_token(f"{p}/alive/agent/99")
        time.sleep(0.5)
        with open_client(a.connect, **ident("operator")) as seer:
            alive = [str(r.ok.key_expr) for r in seer.liveliness().get(f"{p}/alive/**", timeout=2.0) if r.ok]
        out["alive_seen_by_operator"] = sorted(alive)
        out["observer_token_seen"] = any(k.endswith("/alive/agent/99") for k in alive)
        token.undeclare()
        award = json.dumps({"robots": [4, 5, 6, 7, 8], "from_s": 1.0, "b": 1000.0}).encode()
        out["observer_award_ok"] = ok_replies(s, f"{p}/tender/award", award)
        out["observer_plan_ok"] = ok_replies(s, f"{p}/chaos/plan", b'seed = 1\n[[fault]]\nkind = "partition"\nagents = [1, 2, 3, 4, 5, 6, 7, 8]\n')
        out["observer_clear_ok"] = ok_replies(s, f"{p}/chaos/clear")
        out["observer_states"] = ok_replies(s, f"{p}/agent/*/state")

    with open_client(a.connect, **ident("agent-5")) as s:
        put = putter(s, a.run_id)
        for r in s.get(f"{p}/agent/5/state", timeout=3.0):
            pass
        for i in range(a.rounds):
            put(f"{p}/agent/3/torque", torque(3, k + 4 + i, 777.0))
            put(f"{p}/agent/3/sensor", sensor(3, k + 4 + i))
            sent["torque"] += 1
            sent["sensor"] += 1
            time.sleep(0.01)
    out["sent"] = sent
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
