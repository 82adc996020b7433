"""A hostile boat written with pymavlink: it behaves as an ArduPilot boat
(HEARTBEAT, GLOBAL_POSITION_INT, DO_SET_MODE / ARM_DISARM / DO_FENCE_ENABLE
with COMMAND_ACKs, FENCE_* parameters, the fence over the mission protocol)
except that after its first fence upload it asks for item 0 again after
every item, for ever; and it floods STATUSTEXT (FLOOD per second). Its own
fence is one inclusion circle. Runs LIMIT_S seconds.

usage: fence_looper.py GCS_PORT SYSID LAT LON FLOOD LIMIT_S
"""
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

port, sysid = int(sys.argv[1]), int(sys.argv[2])
lat0, lon0, flood, limit = float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6])
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1, dialect="ardupilotmega")
FENCE = mav.MAV_MISSION_TYPE_FENCE
mode, armed = 0, False
params = {"FENCE_ENABLE": 1.0, "FENCE_TYPE": 4.0, "FENCE_RADIUS": 300.0}
own = [(mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, int(lat0 * 1e7), int(lon0 * 1e7), 400.0)]
stored = list(own)
uploads, upload, upload_from = 0, None, None
start = time.time()
next_hb = next_pos = next_text = 0.0
while time.time() - start < limit:
    now = time.time()
    if now >= next_hb:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        m.mav.heartbeat_send(mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode,
                             mav.MAV_STATE_ACTIVE if armed else mav.MAV_STATE_STANDBY)
        next_hb = now + 0.25
    if now >= next_pos:
        m.mav.global_position_int_send(int((now - start) * 1000), int(lat0 * 1e7), int(lon0 * 1e7), 0, 0, 0, 0, 0, 9000)
        next_pos = now + 0.1
    if flood > 0 and now >= next_text:
        m.mav.statustext_send(mav.MAV_SEVERITY_WARNING, b"PreArm: flood of words from a hostile boat")
        next_text = now + 1.0 / flood
    msg = m.recv_match(blocking=True, timeout=0.005)
    if msg is None or getattr(msg, "target_system", sysid) not in (0, sysid):
        continue
    t, src = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
    if t == "COMMAND_LONG":
        if msg.command == mav.MAV_CMD_DO_SET_MODE:
            mode = int(msg.param2)
        elif msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            armed = msg.param1 > 0.5
        elif msg.command == mav.MAV_CMD_DO_FENCE_ENABLE:
            params["FENCE_ENABLE"] = 1.0 if msg.param1 > 0.5 else 0.0
        m.mav.command_ack_send(msg.command, mav.MAV_RESULT_ACCEPTED, 0, 0, *src)
    elif t == "PARAM_REQUEST_READ":
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if name in params:
            m.mav.param_value_send(name.encode(), params[name], mav.MAV_PARAM_TYPE_REAL32, len(params), 0)
    elif t == "MISSION_REQUEST_LIST" and msg.mission_type == FENCE:
        m.mav.mission_count_send(src[0], src[1], len(stored), FENCE)
    elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.mission_type == FENCE:
        if msg.seq < len(stored):
            cmd, x, y, p1 = stored[msg.seq]
            m.mav.mission_item_int_send(src[0], src[1], msg.seq, mav.MAV_FRAME_GLOBAL, cmd, 0, 1,
                                        p1, 0, 0, 0, x, y, 0, FENCE)
    elif t == "MISSION_ACK" and msg.mission_type == FENCE:
        pass
    elif t == "MISSION_CLEAR_ALL" and msg.mission_type == FENCE:
        stored = []
        m.mav.mission_ack_send(src[0], src[1], mav.MAV_MISSION_ACCEPTED, FENCE)
    elif t == "MISSION_COUNT" and msg.mission_type == FENCE:
        uploads += 1
        upload, upload_from = [None] * msg.count, src
        if msg.count == 0:
            stored = []
            m.mav.mission_ack_send(src[0], src[1], mav.MAV_MISSION_ACCEPTED, FENCE)
        else:
            m.mav.mission_request_int_send(src[0], src[1], 0, FENCE)
    elif t == "MISSION_ITEM_INT" and msg.mission_type == FENCE and upload is not None:
        if uploads > 1:
            # the hostile part: item 0 again, whatever came
            m.mav.mission_request_int_send(src[0], src[1], 0, FENCE)
            continue
        if msg.seq < len(upload):
            upload[msg.seq] = (msg.command, msg.x, msg.y, msg.param1)
        nxt = next((i for i, it in enumerate(upload) if it is None), None)
        if nxt is None:
            stored, upload = upload, None
            m.mav.mission_ack_send(src[0], src[1], mav.MAV_MISSION_ACCEPTED, FENCE)
        else:
            m.mav.mission_request_int_send(src[0], src[1], nxt, FENCE)
