#!/usr/bin/env python3
"""Queries every agent's state with the unmodified Python `eclipse-zenoh` client.

Usage: query_states.py --connect tcp/127.0.0.1:7447 --prefix fleet --robots 8 [--timeout 20]

Retries until one well-formed reply per agent arrives (or the timeout), then prints a JSON
summary and exits 0; exits 1 with the reason otherwise.
"""
import argparse
import json
import math
import sys
import time

import zenoh

REQUIRED = ["id", "t", "tick", "q", "dq", "s", "epsilon", "xi", "theta_hat", "tau", "b", "neighbors", "counters"]


def well_formed(state):
    for key in REQUIRED:
        if key not in state:
            return f"missing field {key}"
    for key in ["q", "dq", "s", "epsilon", "xi", "tau"]:
        v = state[key]
        if len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
            return f"{key} is not a finite 2-vector: {v}"
    if len(state["theta_hat"]) != 5:
        return "theta_hat does not have 5 entries"
    for n in state["neighbors"]:
        if not {"id", "weight"} <= set(n):
            return f"neighbour entry without id/weight: {n}"
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--prefix", default="fleet")
    ap.add_argument("--robots", type=int, required=True)
    ap.add_argument("--timeout", type=float, default=20.0)
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([a.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    deadline = time.time() + a.timeout
    last = "no reply"
    with zenoh.open(conf) as session:
        while time.time() < deadline:
            states = {}
            problems = []
            for reply in session.get(f"{a.prefix}/agent/*/state", timeout=3.0):
                if reply.ok is None:
                    problems.append(f"error reply: {reply.err.payload.to_string()}")
                    continue
                try:
                    state = json.loads(reply.ok.payload.to_string())
                except ValueError as e:
                    problems.append(f"{reply.ok.key_expr}: not JSON ({e})")
                    continue
                bad = well_formed(state)
                if bad:
                    problems.append(f"{reply.ok.key_expr}: {bad}")
                    continue
                if str(reply.ok.key_expr) != f"{a.prefix}/agent/{state['id']}/state":
                    problems.append(f"{reply.ok.key_expr} carries id {state['id']}")
                    continue
                if state["id"] in states:
                    problems.append(f"two replies for agent {state['id']}")
                states[state["id"]] = state
            if problems:
                last = "; ".join(problems)
            elif sorted(states) == list(range(1, a.robots + 1)):
                print(json.dumps({"agents": sorted(states), "ticks": {i: s["tick"] for i, s in states.items()}}))
                return 0
            else:
                last = f"replies from agents {sorted(states)}"
            time.sleep(0.2)
    print(f"FAILED: {last}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
