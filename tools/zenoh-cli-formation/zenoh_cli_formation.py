"""A zenoh-cli decoder for the formation fleet: `zenoh ... --decoder formation`.

zenoh-cli (PyPI `zenoh-cli`) finds decoders through the `zenoh_cli.codecs.decoders` entry point;
this package registers `formation`. It prints every payload as one line of JSON:

- the fleet's five binary messages (header `[0xF0, 1, kind, 0]`, little-endian, docs/fleet.md "Key
  expressions") as objects with their `schema` and fields, the same objects as
  `fleet sub --json` / `fleet get --json` print:
  sensor `{schema, robot, tick, seq, t, q, dq}`, torque `{schema, robot, tick, seq, tau,
  theta_hat_norm, b}`, brake `{schema, robot, tick, seq, age_s}`, shared `{schema, robot, tick, seq, r_bar, dr_bar, s_bar}`, bundle
  `{schema, to, tick, seq, topology_version, edges: [{from, weight}], items: [{from, tick, seq,
  r_bar, dr_bar, s_bar}]}`;
- the four batches of an agent host (`fleet/host/{set}/sensor|torque|inbox|shared`, kinds 7-10) as
  `{schema, entries: [...]}`, each entry the object of the message it holds;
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
SENSOR_BATCH, TORQUE_BATCH, BUNDLE_BATCH, SHARED_BATCH = 7, 8, 9, 10
SCHEMAS.update({
    SENSOR_BATCH: "formation/sensor-batch/v1",
    TORQUE_BATCH: "formation/torque-batch/v1",
    BUNDLE_BATCH: "formation/bundle-batch/v1",
    SHARED_BATCH: "formation/shared-batch/v1",
})
# The kinds each batch may hold.
BATCH_OF = {SENSOR_BATCH: (SENSOR,), TORQUE_BATCH: (TORQUE, BRAKE), BUNDLE_BATCH: (BUNDLE,), SHARED_BATCH: (SHARED,)}
MAX_BATCH_ENTRIES = 4096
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


def _message(payload, allowed):
    """One whole message (header included) of one of the kinds `allowed`."""
    if len(payload) < 4 or payload[0] != MAGIC or payload[1] != VERSION or payload[3] != 0:
        raise Malformed("an entry without the fleet's header")
    kind = payload[2]
    if kind not in allowed:
        raise Malformed(f"kind {kind} where {', '.join(SCHEMAS[k] for k in allowed)} is expected")
    msg = _bundle(payload) if kind == BUNDLE else _fixed(kind, payload[4:])
    return {"schema": SCHEMAS[kind], **msg}


def _batch(kind, payload):
    """Header, count u32, then per entry its length u32 and the whole message."""
    if len(payload) < 8:
        raise Malformed(f"{len(payload)} bytes, a batch has at least 8")
    (count,) = struct.unpack_from("<I", payload, 4)
    if not 1 <= count <= MAX_BATCH_ENTRIES:
        raise Malformed(f"{count} entries: a batch holds 1..={MAX_BATCH_ENTRIES}")
    at, entries = 8, []
    for _ in range(count):
        if len(payload) < at + 4:
            raise Malformed(f"{len(payload)} bytes: entry {len(entries) + 1}'s length is missing")
        (n,) = struct.unpack_from("<I", payload, at)
        at += 4
        if len(payload) - at < n:
            raise Malformed(f"entry {len(entries) + 1} of {n} bytes runs past the end")
        entries.append(_message(payload[at:at + n], BATCH_OF[kind]))
        at += n
    if at != len(payload):
        raise Malformed(f"{len(payload) - at} bytes after the last entry")
    return {"entries": entries}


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
            elif kind in BATCH_OF:
                msg = _batch(kind, payload)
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
