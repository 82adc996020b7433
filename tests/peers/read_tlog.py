"""Reads a .tlog with pymavlink and prints how many messages it holds, and
how many have timestamps in order, as JSON. usage: read_tlog.py FILE"""
import json
import sys

from pymavlink import mavutil

m = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
n, bad, last, ordered, types = 0, 0, 0.0, True, {}
while True:
    msg = m.recv_match()
    if msg is None:
        break
    if msg.get_type() == "BAD_DATA":
        bad += 1
        continue
    n += 1
    ts = getattr(msg, "_timestamp", 0.0)
    ordered = ordered and ts >= last
    last = ts
    types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
print(json.dumps({"messages": n, "bad": bad, "ordered": ordered, "types": types}))
