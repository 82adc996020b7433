"""A boat written with pymavlink, independent of usv-gcs: it sends HEARTBEAT
(SURFACE_BOAT, ArduPilot) and GLOBAL_POSITION_INT to a ground station,
obeys DO_SET_MODE and ARM_DISARM with COMMAND_ACKs, counts the
SET_POSITION_TARGET_GLOBAL_INT it gets in GUIDED, and stops (goes silent)
after `want` setpoints or `limit` seconds. Prints a JSON summary.

With KEY_HEX it signs everything it sends with that 32-byte key and
refuses (pymavlink's own check) any frame from the ground station that is
unsigned or badly signed; the summary then has pymavlink's signing counts.

usage: pymav_vehicle.py GCS_PORT SYSID WANT LIMIT_S [KEY_HEX]
"""
import json
import os
import sys
import time

if len(sys.argv) > 5:
    os.environ["MAVLINK20"] = "1"  # signing needs MAVLink 2; mavutil defaults to 1
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

port, sysid, want, limit = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1, dialect="ardupilotmega")
if len(sys.argv) > 5:
    m.setup_signing(bytes.fromhex(sys.argv[5]), sign_outgoing=True)
mode, armed, setpoints, commands = 0, False, 0, []
lat0, lon0 = 22.51, 113.91
start = time.time()
next_hb = next_pos = 0.0
while time.time() - start < limit and setpoints < want:
    now = time.time()
    if now >= next_hb:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        m.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode,
                             mav.MAV_STATE_ACTIVE if armed else mav.MAV_STATE_STANDBY)
        next_hb = now + 0.25
    if now >= next_pos:
        m.mav.global_position_int_send(int((now - start) * 1000), int(lat0 * 1e7), int(lon0 * 1e7), 0, 0, 0, 0, 0, 9000)
        next_pos = now + 0.1
    msg = m.recv_match(blocking=True, timeout=0.05)
    if msg is None:
        continue
    t = msg.get_type()
    if t == "COMMAND_LONG" and msg.target_system in (0, sysid):
        result = mav.MAV_RESULT_ACCEPTED
        if msg.command == mav.MAV_CMD_DO_SET_MODE:
            mode = int(msg.param2)
        elif msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            armed = msg.param1 > 0.5
        elif msg.command != mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = mav.MAV_RESULT_UNSUPPORTED
        commands.append(msg.command)
        m.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    elif t == "SET_POSITION_TARGET_GLOBAL_INT" and msg.target_system == sysid and mode == 15:
        setpoints += 1
sig = m.mav.signing
print(json.dumps({"setpoints": setpoints, "mode": mode, "armed": armed, "commands": commands,
                  "goodsig": sig.goodsig_count, "badsig": sig.badsig_count, "unsigned": sig.unsigned_count}), flush=True)
