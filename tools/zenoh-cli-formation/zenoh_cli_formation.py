"""A zenoh-cli decoder for the formation fleet: `zenoh ... --decoder formation`.

zenoh-cli (PyPI `zenoh-cli`) finds decoders through the `zenoh_cli.codecs.decoders` entry point;
this package registers `formation`. It prints every payload as one line of JSON:

- the fleet's five binary messages (header `[0xF0, 1, kind, 0]`, little-endian, README "Key
  expressions") as objects with their `schema` and fields, the same objects as
  `fleet sub --json` / `fleet get --json` print:
  sensor `{schema, robot, tick, seq, t, q, dq}`, torque `{schema, robot, tick, seq, tau,
  theta_hat_norm, b}`, brake `{schema, robot, tick, seq, age_s}`, shared `{schema, robot, tick, seq, r_bar, dr_bar, s_bar}`, bundle
  `{schema, to, tick, seq, topology_version, edges: [{from, weight}], items: [{from, tick, seq,
  r_bar, dr_bar, s_bar}]}`;
- a payload with our header that does not decode as `{"malformed": reason, "bytes", "hex"}`;
- JSON payloads (states, progress, schedules, the admin space) as compact JSON;
- other text as a JSON string, other bytes as `{"bytes": n, "hex": ...}`.

Messages are recognised by their header, not by their key, so one decoder serves any key
expression (`fleet/agent/1/**`, `fleet/**`).
"""
import json
import math
import struct

MAGIC, VERSION = 0xF0, 1
SENSOR, TORQUE, SHARED, BUNDLE, BRAKE = 1, 2, 3, 5, 6
SCHEMAS = {
    SENSOR: "formation/sensor/v1",
    TORQUE: "formation/torque/v1",
    SHARED: "formation/shared/v1",
    BUNDLE: "formation/bundle/v1",
    BRAKE: "formation/brake/v1",
}
SIZES = {SENSOR: 64, TORQUE: 56, SHARED: 72, BRAKE: 32}
BUNDLE_FIXED, EDGE, ITEM = 40, 12, 68
MAX_BUNDLE_ENTRIES = 4096


class Malformed(ValueError):
    pass


def _v2(values, i):
    return [values[i], values[i + 1]]


def _data(values, i):
    return {"r_bar": _v2(values, i), "dr_bar": _v2(values, i + 2), "s_bar": _v2(values, i + 4)}


def _fixed(kind, body):
    if len(body) + 4 != SIZES[kind]:
        raise Malformed(f"{len(body) + 4} bytes, {SCHEMAS[kind]} is {SIZES[kind]}")
    if kind == SENSOR:
        robot, tick, seq, t, *x = struct.unpack("<IQQd4d", body)
        return {"robot": robot, "tick": tick, "seq": seq, "t": t, "q": x[0:2], "dq": x[2:4]}
    if kind == TORQUE:
        robot, tick, seq, *x = struct.unpack("<IQQ4d", body)
        return {"robot": robot, "tick": tick, "seq": seq, "tau": x[0:2], "theta_hat_norm": x[2], "b": x[3]}
    if kind == BRAKE:
        robot, tick, seq, age = struct.unpack("<IQQd", body)
        return {"robot": robot, "tick": tick, "seq": seq, "age_s": age}
    robot, tick, seq, *x = struct.unpack("<IQQ6d", body)
    return {"robot": robot, "tick": tick, "seq": seq, **_data(x, 0)}


def _bundle(payload):
    if len(payload) < BUNDLE_FIXED:
        raise Malformed(f"{len(payload)} bytes, a bundle has at least {BUNDLE_FIXED}")
    to, tick, seq, version, ne, ni = struct.unpack_from("<IQQQII", payload, 4)
    if ne > MAX_BUNDLE_ENTRIES or ni > MAX_BUNDLE_ENTRIES:
        raise Malformed(f"{ne} edges and {ni} items, at most {MAX_BUNDLE_ENTRIES} each")
    expected = BUNDLE_FIXED + EDGE * ne + ITEM * ni
    if len(payload) != expected:
        raise Malformed(f"{len(payload)} bytes, {ne} edges and {ni} items need {expected}")
    at, edges, items = BUNDLE_FIXED, [], []
    for _ in range(ne):
        frm, w = struct.unpack_from("<Id", payload, at)
        edges.append({"from": frm, "weight": w})
        at += EDGE
    for _ in range(ni):
        frm, t, s, *x = struct.unpack_from("<IQQ6d", payload, at)
        items.append({"from": frm, "tick": t, "seq": s, **_data(x, 0)})
        at += ITEM
    return {"to": to, "tick": tick, "seq": seq, "topology_version": version, "edges": edges, "items": items}


def _finite(obj):
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, list):
        return all(_finite(x) for x in obj)
    if isinstance(obj, dict):
        return all(_finite(x) for x in obj.values())
    return True


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")


def _hex(payload):
    return payload[:64].hex() + ("…" if len(payload) > 64 else "")


def to_object(payload: bytes):
    """The payload as a JSON-serialisable value (see the module's docstring)."""
    payload = bytes(payload)
    if len(payload) >= 4 and payload[0] == MAGIC and payload[1] == VERSION and payload[3] == 0:
        kind = payload[2]
        try:
            if kind in SIZES:
                msg = _fixed(kind, payload[4:])
            elif kind == BUNDLE:
                msg = _bundle(payload)
            else:
                raise Malformed(f"unknown kind {kind}")
            if not _finite(msg):
                raise Malformed("a number is not finite")
            return {"schema": SCHEMAS[kind], **msg}
        except (Malformed, struct.error) as e:
            return {"malformed": str(e), "bytes": len(payload), "hex": _hex(payload)}
    try:
        return json.loads(payload, parse_constant=_no_constant)
    except ValueError:
        pass
    try:
        text = payload.decode("utf-8")
        if text.isprintable():
            return text
    except UnicodeDecodeError:
        pass
    return {"bytes": len(payload), "hex": _hex(payload)}


def decode(key, value: bytes) -> str:
    """The zenoh-cli decoder: one line of JSON per payload."""
    return json.dumps(to_object(value), separators=(",", ":"), allow_nan=False)
