"""A ground station written with pymavlink, independent of usv-gcs. It
listens on a UDP port (printed on the first line), waits for N boats,
checks what they say they are, then for each: GUIDED, arm, and either a
position target (odd sysids) or a velocity target (even sysids), and checks
the ACKs and that the boat moves. Prints one JSON line; exit 0 on success.

pymavlink's udpin sends every message to every client it has heard; the
boats pick theirs by target_system, as on a shared radio link.

usage: pymav_gcs.py N_BOATS LIMIT_S
"""
import json
import math
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

n, limit = int(sys.argv[1]), float(sys.argv[2])
m = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=250, source_component=190, dialect="ardupilotmega")
print(m.port.getsockname()[1], flush=True)
deadline = time.time() + limit
boats = {}  # sysid -> dict(addr, hb, pos, acks)


def fail(why):
    print(json.dumps({"ok": False, "why": why, "boats": {k: {kk: str(vv) for kk, vv in v.items()} for k, v in boats.items()}}), flush=True)
    sys.exit(1)


def pump(timeout=0.05):
    msg = m.recv_match(blocking=True, timeout=timeout)
    if msg is None or msg.get_type() == "BAD_DATA":
        return
    s = msg.get_srcSystem()
    b = boats.setdefault(s, {"acks": []})
    t = msg.get_type()
    if t == "HEARTBEAT":
        b["hb"] = msg
    elif t == "GLOBAL_POSITION_INT":
        b["pos"] = msg
    elif t == "COMMAND_ACK":
        b["acks"].append((msg.command, msg.result))


def send(sysid, msg):
    assert msg.target_system == sysid
    m.mav.send(msg)


def wait(what, cond, secs=20.0):
    end = min(deadline, time.time() + secs)
    while time.time() < end:
        if cond():
            return
        pump()
    fail("timed out: " + what)


def command(sysid, cmd, p1=0.0, p2=0.0):
    boats[sysid]["acks"].clear()
    for _ in range(3):
        send(sysid, m.mav.command_long_encode(sysid, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0))
        end = time.time() + 1.0
        while time.time() < end:
            pump()
            for c, r in boats[sysid]["acks"]:
                if c == cmd:
                    return r
    fail(f"no ACK for {cmd} from {sysid}")


def dist_m(a, b):
    dlat = (a.lat - b.lat) * 1e-7 * 111_320.0
    dlon = (a.lon - b.lon) * 1e-7 * 111_320.0 * math.cos(math.radians(a.lat * 1e-7))
    return math.hypot(dlat, dlon)


wait(f"{n} boats with a position fix",
     lambda: len([b for b in boats.values() if "hb" in b and "pos" in b and b["pos"].lat != 0]) >= n, 30.0)
report = {}
for sysid in sorted(boats):
    hb = boats[sysid]["hb"]
    if hb.type != mav.MAV_TYPE_SURFACE_BOAT or hb.autopilot != mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        fail(f"boat {sysid} says type {hb.type} autopilot {hb.autopilot}")
    modes = mavutil.mode_mapping_bynumber(hb.type)
    report[sysid] = {"mode_before": modes.get(hb.custom_mode) if modes else hb.custom_mode}
for sysid in sorted(boats):
    if command(sysid, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15) != mav.MAV_RESULT_ACCEPTED:
        fail(f"GUIDED refused by {sysid}")
    wait(f"{sysid} in GUIDED", lambda: boats[sysid]["hb"].custom_mode == 15)
    if command(sysid, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mav.MAV_RESULT_ACCEPTED:
        fail(f"arming refused by {sysid}")
    wait(f"{sysid} armed", lambda: boats[sysid]["hb"].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    # an unsupported command gets UNSUPPORTED
    if command(sysid, mav.MAV_CMD_NAV_TAKEOFF) != mav.MAV_RESULT_UNSUPPORTED:
        fail(f"takeoff on {sysid} not UNSUPPORTED")
start = {s: boats[s]["pos"] for s in boats}
end = time.time() + 8.0
while time.time() < end:
    for sysid in sorted(boats):
        p = start[sysid]
        if sysid % 2 == 1:
            # position target 20 m north of the start (type_mask 3580)
            send(sysid, m.mav.set_position_target_global_int_encode(
                0, sysid, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3580,
                p.lat + int(20.0 / 111_320.0 * 1e7), p.lon, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        else:
            # velocity east 1.5 m/s with yaw (type_mask 2535)
            send(sysid, m.mav.set_position_target_global_int_encode(
                0, sysid, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2535,
                0, 0, 0, 0.0, 1.5, 0, 0, 0, 0, math.pi / 2, 0))
    t_end = time.time() + 0.1
    while time.time() < t_end:
        pump(0.02)
for sysid in sorted(boats):
    moved = dist_m(boats[sysid]["pos"], start[sysid])
    report[sysid]["moved_m"] = round(moved, 1)
    if moved < 5.0:
        fail(f"boat {sysid} moved only {moved:.1f} m")
print(json.dumps({"ok": True, "boats": report}), flush=True)
