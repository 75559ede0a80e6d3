"""Writes small ROS 1 / ROS 2 bags with rosbags for the import tests (no ROS install)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def write_bag(path: Path, ros: int, images: list, joints: list, gripper: list, names: list[str],
              image_topic="/head_camera/image_raw", joint_topic="/joint_states", gripper_topic="/gripper_cmd",
              encoding="bgr8") -> None:
    """images: [(t_s, uint8 (H, W, 3) RGB)], joints: [(t_s, radians (len(names),))], gripper: [(t_s, float)]."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_HUMBLE if ros == 2 else Stores.ROS1_NOETIC)
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]

    def header(t):
        stamp = Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return Header(stamp=stamp, frame_id="cam") if ros == 2 else Header(seq=0, stamp=stamp, frame_id="cam")

    ser = store.serialize_cdr if ros == 2 else store.serialize_ros1
    if ros == 2:
        from rosbags.rosbag2 import Writer
        writer = Writer(path, version=9)
    else:
        from rosbags.rosbag1 import Writer
        writer = Writer(path)
    with writer:
        ci = writer.add_connection(image_topic, "sensor_msgs/msg/Image", typestore=store)
        cj = writer.add_connection(joint_topic, "sensor_msgs/msg/JointState", typestore=store)
        cg = writer.add_connection(gripper_topic, "std_msgs/msg/Float32", typestore=store)
        events = []
        for t, img in images:
            data = img[..., ::-1] if encoding == "bgr8" else img
            msg = T["sensor_msgs/msg/Image"](header=header(t), height=img.shape[0], width=img.shape[1],
                                              encoding=encoding, is_bigendian=0, step=img.shape[1] * 3,
                                              data=np.ascontiguousarray(data).reshape(-1))
            events.append((t, ci, ser(msg, "sensor_msgs/msg/Image")))
        for t, q in joints:
            msg = T["sensor_msgs/msg/JointState"](header=header(t), name=list(names),
                                                   position=np.asarray(q, np.float64),
                                                   velocity=np.zeros(0), effort=np.zeros(0))
            events.append((t, cj, ser(msg, "sensor_msgs/msg/JointState")))
        for t, g in gripper:
            events.append((t, cg, ser(T["std_msgs/msg/Float32"](data=float(g)), "std_msgs/msg/Float32")))
        for t, conn, raw in sorted(events, key=lambda e: e[0]):
            writer.write(conn, int(t * 1e9), raw)
