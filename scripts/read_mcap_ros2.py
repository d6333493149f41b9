"""Decodes every ROS 2 (CDR) message of an MCAP recording with `mcap-ros2-support`
(pip install mcap-ros2-support; Foxglove's ROS 2 decoder for Python, which reads the
channel's `ros2msg` schema text) and prints one JSON document: the file's profile, each
ROS 2 topic's schema and count, the messages that failed to decode (with why), the /odom
poses and the JSON /telemetry poses (publish time, x, y, z, roll, pitch, yaw) to compare,
what /cmd_vel, /tf, /imu, /tracksight/prediction and /diagnostics carried. Used by the
recording tests.

    python3 scripts/read_mcap_ros2.py FILE.mcap
"""
import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def rpy(q):
    """Roll, pitch, yaw (REP 103) of a quaternion."""
    x, y, z, w = q.x, q.y, q.z, q.w
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [roll, pitch, yaw]


factory = DecoderFactory()
decoders = {}
out = {
    "profile": None,
    "topics": {},
    "json_topics": 0,
    "failures": [],
    "odom": [],
    "telemetry": [],
    "cmd_vel": {"frames": [], "v": []},
    "tf_pairs": [],
    "imu": 0,
    "markers": {"line_strips": 0, "spheres": 0, "frames": [], "red": 0, "green": 0},
    "diagnostics": {"levels": [], "messages": []},
}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    out["profile"] = reader.get_header().profile
    for schema, channel, message in reader.iter_messages():
        if channel.message_encoding == "json":
            out["json_topics"] += 1
            if channel.topic == "/telemetry":
                t = json.loads(message.data)
                p = t["pose"]
                out["telemetry"].append(
                    [message.publish_time, p["x"], p["y"], p["z"], p["roll"], p["pitch"], p["yaw"]]
                )
            continue
        topic = out["topics"].setdefault(
            channel.topic,
            {"schema": schema.name, "schema_encoding": schema.encoding,
             "message_encoding": channel.message_encoding, "count": 0},
        )
        try:
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            m = decoders[schema.id](message.data)
        except Exception as e:  # noqa: BLE001 - every failure is reported, none raised
            out["failures"].append(f"{channel.topic} #{message.sequence}: {e!r}")
            continue
        topic["count"] += 1
        if channel.topic == "/odom":
            p = m.pose.pose
            assert m.header.frame_id == "odom" and m.child_frame_id == "base_link"
            out["odom"].append(
                [message.publish_time, p.position.x, p.position.y, p.position.z]
                + rpy(p.orientation)
            )
        elif channel.topic == "/cmd_vel":
            twist = m.twist if hasattr(m, "header") else m
            if hasattr(m, "header"):
                out["cmd_vel"]["frames"].append(m.header.frame_id)
            out["cmd_vel"]["v"].append(twist.linear.x)
        elif channel.topic == "/tf":
            for t in m.transforms:
                pair = [t.header.frame_id, t.child_frame_id]
                if pair not in out["tf_pairs"]:
                    out["tf_pairs"].append(pair)
        elif channel.topic == "/imu":
            out["imu"] += 1
        elif channel.topic == "/tracksight/prediction":
            for k in m.markers:
                if k.action != 0:
                    continue
                if k.type == 4:
                    out["markers"]["line_strips"] += 1
                    out["markers"]["red" if k.color.r > 0.8 else "green"] += 1
                elif k.type == 2:
                    out["markers"]["spheres"] += 1
                if k.header.frame_id not in out["markers"]["frames"]:
                    out["markers"]["frames"].append(k.header.frame_id)
        elif channel.topic == "/diagnostics":
            for s in m.status:
                out["diagnostics"]["levels"].append(s.level if isinstance(s.level, int) else s.level[0])
                if s.message not in out["diagnostics"]["messages"]:
                    out["diagnostics"]["messages"].append(s.message)
print(json.dumps(out))
