#!/usr/bin/python3
"""A kinematic tracked robot as a rospy node (ROS 1), for the rosbridge tests.

/cmd_vel (geometry_msgs/Twist) in, integrated as a unicycle at 50 Hz (stopping by itself
0.5 s after the last command, as a base's cmd_vel timeout does); out at 50 Hz: /odom
(nav_msgs/Odometry, odom -> base_link, pose and body twist) and /tf (odom -> base_link),
stamped rospy.Time.now(). Latched /tf_static (unless --no-tf-static): base_link ->
camera_link (x 0.25, z 0.35) and camera_link -> camera_optical (REP 103's optical rotation,
rpy -pi/2, 0, -pi/2). At 10 Hz a depth camera's sensor_msgs/PointCloud2 on /points in
camera_optical, stamped with the pose it was computed from: flat ground (z 0) 0.6 to 6 m
ahead of the camera, +-2 m sideways, every 4 cm (each 5 cm map cell gets a
point), up to the wall; and the face of a wall
across the world at x = --wall-x (4 m wide about the start's y, 1 m tall, every 5 cm); only
points in front of the camera within 8 m.

With --cmd-type stamped, /cmd_vel is geometry_msgs/TwistStamped (as ROS 2's
diff_drive_controller takes it), and each of the first 5 moving commands is printed as
`cmd_stamped V FRAME STAMP NOW` (m/s, header.frame_id, header.stamp and the node's clock, s).

With --watch-estop TOPIC it is a robot-side safety node too: it subscribes TOPIC
(std_msgs/Bool, tracksight's e-stop latch) and prints `estop True|False T` for every message
(T: the node's monotonic clock, s). With --bumper-file PATH it publishes its own bumper on
/bumper (std_msgs/Bool, 10 Hz): true while PATH exists. With --motors-topic TOPIC its motors
obey a safety node (std_msgs/Bool, examples/ros1/estop_watchdog.py): disabled until TOPIC
says true, and while it says false (commands are then ignored); each change is printed as
`motors True|False`.
With --watch-advice it is RViz and rqt's monitor: it subscribes /tracksight/prediction
(visualization_msgs/MarkerArray) and /diagnostics (diagnostic_msgs/DiagnosticArray) and
prints `markers COLOUR POINTS SPHERE FRAME` (COLOUR green|red|grey, SPHERE add|delete) and
`diag LEVEL MESSAGE` whenever what it would show changes.

Prints `robot ready` once publishing.
"""

import argparse
import math
import os
import struct
import sys
import threading
import time

import rospy
from geometry_msgs.msg import TransformStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool
from sensor_msgs.msg import PointCloud2, PointField
from tf2_msgs.msg import TFMessage

CAMERA = (0.25, 0.0, 0.35)  # camera_link in base_link
SAID = threading.Lock()


def say(text):
    """One whole line on stdout: rospy's callbacks run on threads of their own, and print()
    writes the text and its newline apart, so two at once would interleave."""
    with SAID:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
OPTICAL_Q = (-0.5, 0.5, -0.5, 0.5)  # camera_optical in camera_link (x, y, z, w)
CMD_TIMEOUT = 0.5


def transform(parent, child, stamp, t, q):
    m = TransformStamped()
    m.header.frame_id = parent
    m.header.stamp = stamp
    m.child_frame_id = child
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = t
    (m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z,
     m.transform.rotation.w) = q
    return m


def world_points(start_y, wall_x):
    """The wall's face: (x, y, z) in the world (odom)."""
    wall = []
    for i in range(81):
        y = start_y - 2.0 + 0.05 * i
        for k in range(21):
            wall.append((wall_x, y, 0.05 * k))
    return wall


def cloud(stamp, pose, wall, wall_x):
    """The camera's view from `pose` (x, y, yaw) in camera_optical."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    # The camera in the world.
    cx, cy, cz = x + c * CAMERA[0], y + s * CAMERA[0], CAMERA[2]
    pts = []
    # Ground ahead of the camera, up to the wall's plane (nothing is seen beyond it).
    # Every 4 cm: each 5 cm cell of the map gets a point, wherever the camera is.
    for i in range(136):
        ahead = 0.6 + 0.04 * i
        for j in range(101):
            side = -2.0 + 0.04 * j
            gx, gy = cx + c * ahead - s * side, cy + s * ahead + c * side
            if (gx - wall_x) * (cx - wall_x) < 0.0:
                continue
            pts.append((gx, gy, 0.0))
    pts.extend(wall)
    data = bytearray()
    n = 0
    for (px, py, pz) in pts:
        # world -> camera_link (axes of base_link), then -> optical (x right, y down,
        # z forward).
        dx, dy, dz = px - cx, py - cy, pz - cz
        fwd = c * dx + s * dy
        left = -s * dx + c * dy
        ox, oy, oz = -left, -dz, fwd
        if oz <= 0.05 or ox * ox + oy * oy + oz * oz > 64.0:
            continue
        data += struct.pack("<fff", ox, oy, oz)
        n += 1
    m = PointCloud2()
    m.header.stamp = stamp
    m.header.frame_id = "camera_optical"
    m.height = 1
    m.width = n
    m.fields = [PointField(name, off, PointField.FLOAT32, 1)
                for name, off in (("x", 0), ("y", 4), ("z", 8))]
    m.is_bigendian = False
    m.point_step = 12
    m.row_step = 12 * n
    m.data = bytes(data)
    m.is_dense = True
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x", type=float, default=140.0)
    ap.add_argument("--y", type=float, default=0.0)
    ap.add_argument("--yaw", type=float, default=0.0)
    ap.add_argument("--wall-x", type=float, default=None)
    ap.add_argument("--no-tf-static", action="store_true")
    ap.add_argument("--cmd-type", choices=["twist", "stamped"], default="twist")
    ap.add_argument("--watch-estop", default=None)
    ap.add_argument("--bumper-file", default=None)
    ap.add_argument("--motors-topic", default=None)
    ap.add_argument("--watch-advice", action="store_true")
    args = ap.parse_args(rospy.myargv()[1:])
    wall_x = args.wall_x if args.wall_x is not None else args.x + 3.5

    rospy.init_node("tracked_robot")
    lock = threading.Lock()
    cmd = {"v": 0.0, "w": 0.0, "at": None}

    def on_cmd(m):
        with lock:
            cmd["v"], cmd["w"], cmd["at"] = m.linear.x, m.angular.z, rospy.get_time()

    printed = [0]

    def on_stamped(m):
        on_cmd(m.twist)
        if m.twist.linear.x > 0.01 and printed[0] < 5:
            printed[0] += 1
            say("cmd_stamped %.3f %s %.3f %.3f" % (m.twist.linear.x, m.header.frame_id,
                                                  m.header.stamp.to_sec(), rospy.get_time()))

    if args.cmd_type == "stamped":
        rospy.Subscriber("/cmd_vel", TwistStamped, on_stamped, queue_size=10)
    else:
        rospy.Subscriber("/cmd_vel", Twist, on_cmd, queue_size=10)
    if args.watch_estop:
        rospy.Subscriber(args.watch_estop, Bool,
                         lambda m: say("estop %s %.3f" % (m.data, time.monotonic())),
                         queue_size=10)
    motors = {"on": args.motors_topic is None}

    def on_motors(m):
        if m.data != motors["on"]:
            say("motors %s" % m.data)
        motors["on"] = m.data

    if args.motors_topic:
        rospy.Subscriber(args.motors_topic, Bool, on_motors, queue_size=10)
    if args.watch_advice:
        from diagnostic_msgs.msg import DiagnosticArray
        from visualization_msgs.msg import MarkerArray
        shown = {"markers": None, "diag": None}

        def on_markers(m):
            line, sphere = m.markers[0], m.markers[1]
            c = line.color
            colour = "green" if c.g > 0.7 else ("red" if c.r > 0.8 else "grey")
            said = "markers %s %d %s %s" % (colour, len(line.points),
                                            "add" if sphere.action == 0 else "delete",
                                            line.header.frame_id)
            key = said.split()[1], said.split()[3]
            if key != shown["markers"]:
                shown["markers"] = key
                say(said)

        def on_diag(m):
            s = m.status[0]
            said = "diag %d %s" % (ord(s.level) if isinstance(s.level, bytes) else s.level,
                                   s.message)
            if said.split()[1] != shown["diag"]:
                shown["diag"] = said.split()[1]
                say(said)

        rospy.Subscriber("/tracksight/prediction", MarkerArray, on_markers, queue_size=10)
        rospy.Subscriber("/diagnostics", DiagnosticArray, on_diag, queue_size=10)
    bumper_pub = rospy.Publisher("/bumper", Bool, queue_size=2) if args.bumper_file else None
    odom_pub = rospy.Publisher("/odom", Odometry, queue_size=10)
    tf_pub = rospy.Publisher("/tf", TFMessage, queue_size=100)
    points_pub = rospy.Publisher("/points", PointCloud2, queue_size=2)
    if not args.no_tf_static:
        static = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        now = rospy.Time.now()
        static.publish(TFMessage([
            transform("base_link", "camera_link", now, CAMERA, (0.0, 0.0, 0.0, 1.0)),
            transform("camera_link", "camera_optical", now, (0.0, 0.0, 0.0), OPTICAL_Q),
        ]))
    wall = world_points(args.y, wall_x)

    x, y, yaw = args.x, args.y, args.yaw
    rate = rospy.Rate(50)
    last = rospy.Time.now()
    k = 0
    ready = False
    while not rospy.is_shutdown():
        now = rospy.Time.now()
        dt = min(max((now - last).to_sec(), 0.0), 0.1)
        last = now
        with lock:
            v, w, at = cmd["v"], cmd["w"], cmd["at"]
        if at is None or now.to_sec() - at > CMD_TIMEOUT or not motors["on"]:
            v, w = 0.0, 0.0
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
        q = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))

        o = Odometry()
        o.header.stamp = now
        o.header.frame_id = "odom"
        o.child_frame_id = "base_link"
        o.pose.pose.position.x, o.pose.pose.position.y = x, y
        (o.pose.pose.orientation.x, o.pose.pose.orientation.y, o.pose.pose.orientation.z,
         o.pose.pose.orientation.w) = q
        o.twist.twist.linear.x = v
        o.twist.twist.angular.z = w
        tf_pub.publish(TFMessage([transform("odom", "base_link", now, (x, y, 0.0), q)]))
        odom_pub.publish(o)
        if k % 5 == 0:
            points_pub.publish(cloud(now, (x, y, yaw), wall, wall_x))
            if bumper_pub is not None:
                bumper_pub.publish(Bool(os.path.exists(args.bumper_file)))
        k += 1
        if not ready:
            ready = True
            say("robot ready")
        try:
            rate.sleep()
        except rospy.ROSInterruptException:
            break


if __name__ == "__main__":
    main()
