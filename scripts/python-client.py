#!/usr/bin/env python3
"""Reads a running `shoal up`'s telemetry with Python's eclipse-zenoh (pip install
eclipse-zenoh), knowing nothing of shoal's code: prints the first N `shoal/<id>/nav`
samples as JSON and exits 0, or exits 1 if none arrives within the timeout.

Usage: scripts/python-client.py ENDPOINT [VEHICLE] [N]
  e.g. shoal up configs/paper/fig2-constrained.toml --listen tcp/127.0.0.1:7447 &
       scripts/python-client.py tcp/127.0.0.1:7447 auv2 5
"""
import json
import sys
import threading

import zenoh

endpoint = sys.argv[1]
vehicle = sys.argv[2] if len(sys.argv) > 2 else "auv2"
count = int(sys.argv[3]) if len(sys.argv) > 3 else 5

conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("connect/timeout_ms", "20000")
conf.insert_json5("scouting/multicast/enabled", "false")

got = []
done = threading.Event()


def on_sample(sample):
    if len(got) < count:
        got.append(json.loads(sample.payload.to_string()))
        print(json.dumps(got[-1]), flush=True)
    if len(got) >= count:
        done.set()


with zenoh.open(conf) as session:
    sub = session.declare_subscriber(f"shoal/{vehicle}/nav", on_sample)
    ok = done.wait(timeout=30)
    sub.undeclare()
sys.exit(0 if ok and all({"t_s", "e_m", "n_m", "heading_deg", "speed_mps"} <= set(n) for n in got) else 1)
