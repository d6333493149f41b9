#!/usr/bin/env python3
"""The robot's side of tracksight's e-stop (`serve --ros-estop-topic /tracksight/estop`), a
rospy node: the motors are enabled (std_msgs/Bool on /motors_enabled) only while tracksight
says its e-stop is not latched and has said so within the last 1.5 s; a latched e-stop, a
lost link or a stopped server disables them. Run: rosrun or python3 estop_watchdog.py."""
import rospy
from std_msgs.msg import Bool

rospy.init_node("tracksight_estop_watchdog")
motors = rospy.Publisher("/motors_enabled", Bool, queue_size=1, latch=True)
heard = {"latched": True, "at": None}


def on_estop(msg):
    heard["latched"], heard["at"] = msg.data, rospy.get_time()


rospy.Subscriber(rospy.get_param("~topic", "/tracksight/estop"), Bool, on_estop)
rate = rospy.Rate(20)
while not rospy.is_shutdown():
    silent = heard["at"] is None or rospy.get_time() - heard["at"] > 1.5
    motors.publish(Bool(not (heard["latched"] or silent)))
    rate.sleep()
