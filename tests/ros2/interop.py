"""posefm node against an independent DDS: Eclipse Cyclone DDS (the `cyclonedds` package, a
default ROS 2 middleware) with the ROS 2 message types declared as IDL structs. Run it inside a
network namespace of its own (tests/ros2_node.rs makes one with `unshare --net`), so no packet
leaves it:

    python tests/ros2/interop.py POSEFM WEIGHTS WORKDIR

It starts `posefm node` and publishes CameraInfo and generated frames as a camera driver would
(sensor-data QoS), stamped when sent. Paced, one frame per odometry received; then a burst
faster than the engine, whose drops must be counted with the odometry in order. The paced frames
are then written as a ROS 2 bag with the same stamps and run through `posefm run --bag`: every
Odometry received must equal the bag's, byte for byte once serialised, and every /tf transform
its pose. Prints the figures as one JSON line; exits non-zero on any difference.
"""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from mcap.reader import make_reader
from mcap.writer import Writer

DOMAIN = 7
W, H = 64, 48
PACED, BURST = 6, 16


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Vector3
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


def frame(i):
    """A textured frame moving right by 1 px per frame."""
    y, x = np.mgrid[0:H, 0:W]
    x = x + i
    r = 128 + 100 * np.sin(x / 5.0) * np.cos(y / 7.0)
    g = 128 + 100 * np.sin((x + y) / 9.0)
    b = 128 + 100 * np.cos(x / 3.0 - y / 11.0)
    return np.stack([r, g, b], -1).clip(0, 255).astype(np.uint8)


def image(i, stamp):
    return Image(Header(Time(*stamp), "camera_optical"), H, W, "rgb8", 0, 3 * W, frame(i).tobytes())


def camera_info(stamp):
    k = [60.0, 0, 32.0, 0, 60.0, 24.0, 0, 0, 1]
    p = [60.0, 0, 32.0, 0, 0, 60.0, 24.0, 0, 0, 0, 1, 0]
    return CameraInfo(Header(Time(*stamp), "camera_optical"), H, W, "plumb_bob", [0.0] * 5, k,
                      [1.0, 0, 0, 0, 1, 0, 0, 0, 1], p, 0, 0, RegionOfInterest(0, 0, 0, 0, False))


def write_bag(path, stamps):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="tests/ros2/interop.py")
        image_schema = w.register_schema("sensor_msgs/msg/Image", "ros2msg", b"")
        info_schema = w.register_schema("sensor_msgs/msg/CameraInfo", "ros2msg", b"")
        images = w.register_channel("/cam/image_raw", "cdr", image_schema)
        infos = w.register_channel("/cam/camera_info", "cdr", info_schema)
        for i, s in enumerate(stamps):
            t = s[0] * 10**9 + s[1]
            w.add_message(infos, log_time=t, publish_time=t, data=camera_info(s).serialize())
            w.add_message(images, log_time=t, publish_time=t, data=image(i, s).serialize())
        w.finish()


def bag_odometry(path):
    with open(path, "rb") as f:
        return [Odometry.deserialize(m.data) for _, c, m in make_reader(f).iter_messages()
                if c.topic == "/posefm/odometry"]


def take_all(reader):
    return [s for s in reader.take(N=100) if isinstance(s, (Odometry, TFMessage))]


def main(posefm, weights, work):
    os.makedirs(work, exist_ok=True)
    log = open(os.path.join(work, "node.log"), "w")
    # --child-frame-id camera: the bag's child frame (the default is each image's frame_id).
    node = subprocess.Popen([posefm, "node", "-w", weights, "--image-topic", "/cam/image_raw",
                             "--network", "127.0.0.1", "--domain-id", str(DOMAIN), "--status-every", "2",
                             "--child-frame-id", "camera", "--record", os.path.join(work, "record")],
                            stderr=log)
    try:
        stamps, received, everything, figures = exchange(node)
    finally:
        node.send_signal(signal.SIGINT)
        code = node.wait(timeout=60)
        log.close()
    text = open(os.path.join(work, "node.log")).read()
    assert code == 0, f"node exited {code}:\n{text}"
    last = [l for l in text.splitlines() if l.startswith("node: processed")][-1]
    figures["node_status"] = last
    numbers = [int(w.strip(",")) for w in last.split(";")[0].split() if w.strip(",").isdigit()]
    processed, dropped, skipped, arrived = numbers
    assert arrived == PACED + BURST, (last, figures)
    assert processed == figures["odometry_received"], (last, figures)
    assert processed + dropped + skipped == arrived and skipped == 0, last
    assert dropped > 0, f"a burst faster than the engine drops frames: {last}"
    # --record: the odometry bag of what was processed is what was published.
    recorded = bag_odometry(os.path.join(work, "record", "odometry.mcap"))
    assert [o.serialize() for o in recorded] == [o.serialize() for o in everything], "--record"
    assert os.path.exists(os.path.join(work, "record", "trajectory.tum"))

    # The same paced frames, with the stamps they were sent with, through `posefm run --bag`.
    bag = os.path.join(work, "frames.mcap")
    write_bag(bag, stamps)
    expected_bag = os.path.join(work, "odometry.mcap")
    subprocess.run([posefm, "-q", "run", "--bag", bag, "-w", weights, "-o", os.path.join(work, "run"),
                    "--odometry-out", expected_bag], check=True)
    expected = bag_odometry(expected_bag)
    assert len(expected) == PACED, len(expected)
    for i, (got, want) in enumerate(zip(received, expected)):
        assert got.serialize() == want.serialize(), f"frame {i}: {got} != {want}"
    figures["paced_equal_to_bag"] = PACED
    print(json.dumps(figures))


def now():
    t = time.time_ns()
    return (t // 10**9, t % 10**9)


def exchange(node):
    dp = DomainParticipant(DOMAIN)
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100),
                   Policy.Durability.Volatile)
    # The images as camera drivers publish them (sensor data); CameraInfo reliable, as some
    # drivers publish it: a publisher of other QoS connects too. /tf read best effort.
    images = DataWriter(dp, Topic(dp, "rt/cam/image_raw", Image), qos=sensor)
    infos = DataWriter(dp, Topic(dp, "rt/cam/camera_info", CameraInfo), qos=reliable)
    odom = DataReader(dp, Topic(dp, "rt/posefm/odometry", Odometry), qos=reliable)
    tf = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=sensor)
    deadline = time.time() + 60
    while images.get_publication_matched_status().current_count == 0 or \
            infos.get_publication_matched_status().current_count == 0 or \
            odom.get_subscription_matched_status().current_count == 0 or \
            tf.get_subscription_matched_status().current_count == 0:
        assert node.poll() is None, "the node exited"
        assert time.time() < deadline, "the node was not discovered in 60 s"
        time.sleep(0.1)
    time.sleep(1.0)

    stamps, received, transforms, latencies = [], [], [], []
    for i in range(PACED):
        s = now()
        stamps.append(s)
        sent = time.time()
        infos.write(camera_info(s))
        images.write(image(i, s))
        while len(received) <= i:
            assert node.poll() is None, "the node exited"
            assert time.time() < sent + 120, f"no odometry for frame {i} in 120 s"
            got = take_all(odom)
            received += got
            if got:
                latencies.append(time.time() - sent)
            transforms += take_all(tf)
            time.sleep(0.01)
    time.sleep(0.5)
    transforms += take_all(tf)
    assert len(transforms) == PACED, len(transforms)
    for t, o in zip(transforms, received):
        (ts,) = t.transforms
        p = o.pose.pose
        assert ts.header == o.header and ts.child_frame_id == o.child_frame_id == "camera"
        assert (ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z) == \
            (p.position.x, p.position.y, p.position.z) and ts.transform.rotation == p.orientation

    # The burst: 50 frames per second, faster than the engine runs.
    for i in range(BURST):
        images.write(image(PACED + i, now()))
        time.sleep(0.02)
    quiet_since = time.time()
    while time.time() < quiet_since + 15:
        got = take_all(odom)
        if got:
            received += got
            quiet_since = time.time()
        time.sleep(0.05)
    order = [(o.header.stamp.sec, o.header.stamp.nanosec) for o in received]
    assert order == sorted(set(order)), f"odometry out of order: {order}"
    lat = sorted(latencies)
    return stamps, received[:PACED], received, {
        "frames_sent": PACED + BURST,
        "odometry_received": len(received),
        "paced_latency_s_median": lat[len(lat) // 2],
        "paced_latency_s_max": lat[-1],
    }


if __name__ == "__main__":
    main(*sys.argv[1:4])
