#!/usr/bin/env python3
"""The ROS 2 (rclpy) twin of examples/ros1/estop_watchdog.py, for
`serve --ros-estop-topic /tracksight/estop` through ROS 2's rosbridge_server: the motors are
enabled (std_msgs/Bool on /motors_enabled, transient-local like a latched ROS 1 topic) only
while tracksight says its e-stop is not latched and has said so within the last 1.5 s.
Run: python3 estop_watchdog.py [--ros-args -p topic:=/tracksight/estop]. The tests run the
ROS 1 node; this one has not been run here (no ROS 2 on the test machines)."""
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Bool


class Watchdog(Node):
    def __init__(self):
        super().__init__("tracksight_estop_watchdog")
        topic = self.declare_parameter("topic", "/tracksight/estop").value
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.motors = self.create_publisher(Bool, "/motors_enabled", latched)
        self.latched, self.at = True, None
        self.create_subscription(Bool, topic, self.on_estop, 10)
        self.create_timer(0.05, self.tick)

    def on_estop(self, msg):
        self.latched, self.at = msg.data, self.get_clock().now()

    def tick(self):
        silent = self.at is None or (self.get_clock().now() - self.at).nanoseconds > 1.5e9
        self.motors.publish(Bool(data=not (self.latched or silent)))


rclpy.init()
rclpy.spin(Watchdog())
