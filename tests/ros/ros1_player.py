"""Play a ROS 1 bag's messages to a live roscore, as ``rosbag play --clock`` does, and record the node's paths.

    python ros1_player.py BAG OUT.json PATH_TOPIC

Publishes ``/clock`` at each message's time (the node runs on ``/use_sim_time``), every topic with its recorded
type (``/tf_static`` and ``/goal_pose`` latched), and after each image waits for the path stamped with it
(lock-step, so the node plans on every frame, as the replay does). Writes
``{"paths": [{"stamp": ns, "path": [[x, y], ...], "latency_ms": wall ms from publishing the image to receiving
its path}], "missing": [stamps]}``.
"""

from __future__ import annotations

import json
import sys
import threading
import time

sys.path.append("/usr/lib/python3/dist-packages")

import roslib.message  # noqa: E402
import rospy  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rosbags.rosbag1 import Reader  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402


def main(bag: str, out: str, path_topic: str) -> int:
    rospy.init_node("bag_player", disable_signals=True)
    got: dict[int, tuple[list, float]] = {}
    cond = threading.Condition()

    def on_path(msg: Path) -> None:
        with cond:
            got[msg.header.stamp.to_nsec()] = ([[p.pose.position.x, p.pose.position.y] for p in msg.poses[1:]],
                                               time.perf_counter())
            cond.notify_all()

    rospy.Subscriber(path_topic, Path, on_path, queue_size=100)
    clock = rospy.Publisher("/clock", Clock, queue_size=10)
    pubs, paths, missing = {}, [], []
    with Reader(bag) as reader:
        for conn in reader.connections:
            cls = roslib.message.get_message_class(conn.msgtype.replace("/msg/", "/"))
            latch = conn.topic in ("/tf_static", "/goal_pose")
            pubs[conn.topic] = (rospy.Publisher(conn.topic, cls, queue_size=100, latch=latch), cls)
        image_topic = next(c.topic for c in reader.connections if c.msgtype.startswith("sensor_msgs/msg/") and
                           "Image" in c.msgtype)
        deadline = time.time() + 120
        while pubs[image_topic][0].get_num_connections() == 0 or \
                pubs["/odom"][0].get_num_connections() == 0 or pubs["/tf_static"][0].get_num_connections() == 0:
            if time.time() > deadline:
                print("the node never subscribed", file=sys.stderr)
                return 1
            time.sleep(0.1)
        time.sleep(0.5)
        for conn, t, raw in reader.messages():
            clock.publish(Clock(clock=rospy.Time(t // 1_000_000_000, t % 1_000_000_000)))
            pub, cls = pubs[conn.topic]
            msg = cls()
            msg.deserialize(raw)
            sent = time.perf_counter()
            pub.publish(msg)
            if conn.topic == image_topic:
                stamp = msg.header.stamp.to_nsec()
                with cond:
                    if not cond.wait_for(lambda s=stamp: s in got, timeout=60):
                        missing.append(stamp)
                        continue
                path, received = got[stamp]
                paths.append({"stamp": stamp, "path": path, "latency_ms": 1e3 * (received - sent)})
            else:
                time.sleep(0.002)  # let the node's callbacks take TF and odometry before the next image
    with open(out, "w") as f:
        json.dump({"paths": paths, "missing": missing}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:4]))
