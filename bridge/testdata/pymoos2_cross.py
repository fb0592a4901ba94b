"""The MOOS codec's cross-test with pymoos2 (PyPI), an independent implementation.

Reads JSON on stdin: {"decode": [packet hex, ...], "encode": [[message, ...], ...]},
each message its fields (doubles and the string value as the hex of their bytes).
Writes JSON: pymoos2's decoding of each packet (in the same fields) and its encoding of
each list of messages as one packet (hex). The Rust test compares both with its own.
"""
import json
import struct
import sys

from pymoos2.core import MOOSCommPkt
from pymoos2.core.MOOSMsg import MOOSMsg
from pymoos2.core.constants import DATA_BINARY


def d2h(x):
    return struct.pack("<d", x).hex()


def h2d(h):
    return struct.unpack("<d", bytes.fromhex(h))[0]


def fields(m):
    sval = m.sval if isinstance(m.sval, (bytes, bytearray)) else m.sval.encode()
    return {
        "id": m.msg_id, "kind": m.msg_type, "data_type": m.data_type,
        "src": m.src, "src_aux": m.src_aux, "community": m.community, "key": m.key,
        "time": d2h(m.time), "val": d2h(m.val), "val2": d2h(m.val2), "sval": bytes(sval).hex(),
    }


def message(f):
    m = MOOSMsg()
    m.msg_id = f["id"]
    m.msg_type = f["kind"]
    m.data_type = f["data_type"]
    m.src, m.src_aux, m.community, m.key = f["src"], f["src_aux"], f["community"], f["key"]
    m.time, m.val, m.val2 = h2d(f["time"]), h2d(f["val"]), h2d(f["val2"])
    raw = bytes.fromhex(f["sval"])
    m.sval = raw if f["data_type"] == DATA_BINARY else raw.decode()
    return m


req = json.load(sys.stdin)
print(json.dumps({
    "decoded": [[fields(m) for m in MOOSCommPkt.unpack(bytes.fromhex(p))] for p in req["decode"]],
    "encoded": [MOOSCommPkt.pack([message(f) for f in ms]).hex() for ms in req["encode"]],
}))
