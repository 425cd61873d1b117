#!/usr/bin/env python3
"""Interop with an independent DDS implementation (Eclipse Cyclone DDS, via the `cyclonedds`
package from PyPI): a Cyclone publisher drives `ff3d node` with the demo bag's PointCloud2,
Image, CameraInfo, PoseStamped and /tf_static, and Cyclone subscribers decode the node's
vision_msgs/Detection3DArray and visualization_msgs/MarkerArray on the standard ROS 2 topic
and type names (rt/..., pkg::msg::dds_::Name_). The detections must equal what `ff3d replay`
writes for the same bag (decoded independently with mcap-ros2-support). The node runs with
RMW_IMPLEMENTATION=rmw_cyclonedds_cpp, and the peer calls its parameter services as
rmw_cyclonedds does (rq/.../rr/... topics, a client id and sequence number before the request):
`ros2 param describe`, `get` and a refused `set` from a Cyclone DDS ROS 2 install. The node's
log lines must reach a /rosout reader that joined after it started (rcl_interfaces/Log).

Run it inside a private network namespace (DESIGN.md's network rule), e.g.
  unshare -n sh -c 'ip link set lo up; ip route add 224.0.0.0/4 dev lo; \
      .venv/bin/python tests/interop/dds_peer.py --ff3d target/release/ff3d'
"""


import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, int64, sequence, uint8, uint32, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from mcap_ros2.reader import read_ros2_messages


def ros(pkg: str, name: str) -> str:
    return f"{pkg}::msg::dds_::{name}_"


# --------------------------------------------------------------------- message types (IDL)
@dataclass
class Time(IdlStruct, typename=ros("builtin_interfaces", "Time")):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename=ros("builtin_interfaces", "Duration")):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename=ros("std_msgs", "Header")):
    stamp: Time
    frame_id: str


@dataclass
class PointField(IdlStruct, typename=ros("sensor_msgs", "PointField")):
    name: str
    offset: uint32
    datatype: uint8
    count: uint32


@dataclass
class PointCloud2(IdlStruct, typename=ros("sensor_msgs", "PointCloud2")):
    header: Header
    height: uint32
    width: uint32
    fields: sequence[PointField]
    is_bigendian: bool
    point_step: uint32
    row_step: uint32
    data: sequence[uint8]
    is_dense: bool


@dataclass
class Image(IdlStruct, typename=ros("sensor_msgs", "Image")):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename=ros("sensor_msgs", "RegionOfInterest")):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename=ros("sensor_msgs", "CameraInfo")):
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
class Point(IdlStruct, typename=ros("geometry_msgs", "Point")):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename=ros("geometry_msgs", "Vector3")):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename=ros("geometry_msgs", "Quaternion")):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename=ros("geometry_msgs", "Pose")):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename=ros("geometry_msgs", "PoseStamped")):
    header: Header
    pose: Pose


@dataclass
class Transform(IdlStruct, typename=ros("geometry_msgs", "Transform")):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename=ros("geometry_msgs", "TransformStamped")):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename=ros("tf2_msgs", "TFMessage")):
    transforms: sequence[TransformStamped]


@dataclass
class PoseWithCovariance(IdlStruct, typename=ros("geometry_msgs", "PoseWithCovariance")):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class ObjectHypothesis(IdlStruct, typename=ros("vision_msgs", "ObjectHypothesis")):
    class_id: str
    score: float64


@dataclass
class ObjectHypothesisWithPose(IdlStruct, typename=ros("vision_msgs", "ObjectHypothesisWithPose")):
    hypothesis: ObjectHypothesis
    pose: PoseWithCovariance


@dataclass
class BoundingBox3D(IdlStruct, typename=ros("vision_msgs", "BoundingBox3D")):
    center: Pose
    size: Vector3


@dataclass
class Detection3D(IdlStruct, typename=ros("vision_msgs", "Detection3D")):
    header: Header
    results: sequence[ObjectHypothesisWithPose]
    bbox: BoundingBox3D
    id: str


@dataclass
class Detection3DArray(IdlStruct, typename=ros("vision_msgs", "Detection3DArray")):
    header: Header
    detections: sequence[Detection3D]


@dataclass
class ColorRGBA(IdlStruct, typename=ros("std_msgs", "ColorRGBA")):
    r: float32
    g: float32
    b: float32
    a: float32


@dataclass
class CompressedImage(IdlStruct, typename=ros("sensor_msgs", "CompressedImage")):
    header: Header
    format: str
    data: sequence[uint8]


@dataclass
class UVCoordinate(IdlStruct, typename=ros("visualization_msgs", "UVCoordinate")):
    u: float32
    v: float32


@dataclass
class MeshFile(IdlStruct, typename=ros("visualization_msgs", "MeshFile")):
    filename: str
    data: sequence[uint8]


@dataclass
class Marker(IdlStruct, typename=ros("visualization_msgs", "Marker")):
    header: Header
    ns: str
    id: int32
    type: int32
    action: int32
    pose: Pose
    scale: Vector3
    color: ColorRGBA
    lifetime: Duration
    frame_locked: bool
    points: sequence[Point]
    colors: sequence[ColorRGBA]
    texture_resource: str
    texture: CompressedImage
    uv_coordinates: sequence[UVCoordinate]
    text: str
    mesh_resource: str
    mesh_file: MeshFile
    mesh_use_embedded_materials: bool


@dataclass
class MarkerArray(IdlStruct, typename=ros("visualization_msgs", "MarkerArray")):
    markers: sequence[Marker]


@dataclass
class Log(IdlStruct, typename=ros("rcl_interfaces", "Log")):
    stamp: Time
    level: uint8
    name: str
    msg: str
    file: str
    function: str
    line: uint32


LEVELS = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "FATAL"}


def check_rosout(lines: list, err: str, started_at: float, problems: list) -> int:
    """The node's /rosout lines, as rcl sends them: each one of its stderr lines (same level,
    logger and text), stamped with the system clock, naming its source; the start-up line, logged
    before this reader joined, reached it (transient local)."""
    # (The reader also takes the invalid sample that says the node's writer is gone.)
    mine = [m for m in lines if isinstance(m, Log) and m.name == "ff3d"]
    if not any(m.level == 20 and m.msg.startswith("node /ff3d on DDS domain") for m in mine):
        problems.append(f"/rosout lacks the start-up line; got {[m.msg[:60] for m in mine][:5]}")
    if not any(m.level == 20 and m.msg.startswith("stopped after") for m in mine):
        problems.append("/rosout lacks the shutdown line")
    if not any(m.level == 30 and m.msg.startswith("parameter request failed (1 so far)") for m in mine):
        problems.append("/rosout lacks the warning of the truncated request")
    for m in mine:
        if f"[{LEVELS.get(m.level, m.level)}] [ff3d]: {m.msg}" not in err:
            problems.append(f"/rosout line not on stderr at that level: {m.level} {m.msg[:80]!r}")
        stamp = m.stamp.sec + m.stamp.nanosec * 1e-9
        if not started_at - 5 <= stamp <= time.time() + 5:
            problems.append(f"/rosout stamp {stamp} outside this run ({started_at} to now)")
        if not m.file.endswith(".rs") or m.line == 0:
            problems.append(f"/rosout source {m.file}:{m.line}")
    return len(mine)


# --------------------------------------------------------------------- parameter services
# rcl_interfaces, and the request/reply wrapping of rmw_cyclonedds_cpp: its header (the
# client's id, a sequence number) comes first in the payload, and the reply echoes it.
def srv(name: str, part: str) -> str:
    return f"rcl_interfaces::srv::dds_::{name}_{part}_"


@dataclass
class ParameterValue(IdlStruct, typename=ros("rcl_interfaces", "ParameterValue")):
    type: uint8
    bool_value: bool
    integer_value: int64
    double_value: float64
    string_value: str
    byte_array_value: sequence[uint8]
    bool_array_value: sequence[bool]
    integer_array_value: sequence[int64]
    double_array_value: sequence[float64]
    string_array_value: sequence[str]


@dataclass
class Parameter(IdlStruct, typename=ros("rcl_interfaces", "Parameter")):
    name: str
    value: ParameterValue


@dataclass
class FloatingPointRange(IdlStruct, typename=ros("rcl_interfaces", "FloatingPointRange")):
    from_value: float64
    to_value: float64
    step: float64


@dataclass
class IntegerRange(IdlStruct, typename=ros("rcl_interfaces", "IntegerRange")):
    from_value: int64
    to_value: int64
    step: uint64


@dataclass
class ParameterDescriptor(IdlStruct, typename=ros("rcl_interfaces", "ParameterDescriptor")):
    name: str
    type: uint8
    description: str
    additional_constraints: str
    read_only: bool
    dynamic_typing: bool
    floating_point_range: sequence[FloatingPointRange, 1]
    integer_range: sequence[IntegerRange, 1]


@dataclass
class SetParametersResult(IdlStruct, typename=ros("rcl_interfaces", "SetParametersResult")):
    successful: bool
    reason: str


@dataclass
class DescribeRequest(IdlStruct, typename=srv("DescribeParameters", "Request")):
    client_id: uint64
    sequence_number: int64
    names: sequence[str]


@dataclass
class DescribeResponse(IdlStruct, typename=srv("DescribeParameters", "Response")):
    client_id: uint64
    sequence_number: int64
    descriptors: sequence[ParameterDescriptor]


@dataclass
class GetRequest(IdlStruct, typename=srv("GetParameters", "Request")):
    client_id: uint64
    sequence_number: int64
    names: sequence[str]


@dataclass
class GetResponse(IdlStruct, typename=srv("GetParameters", "Response")):
    client_id: uint64
    sequence_number: int64
    values: sequence[ParameterValue]


@dataclass
class SetRequest(IdlStruct, typename=srv("SetParameters", "Request")):
    client_id: uint64
    sequence_number: int64
    parameters: sequence[Parameter]


@dataclass
class SetResponse(IdlStruct, typename=srv("SetParameters", "Response")):
    client_id: uint64
    sequence_number: int64
    results: sequence[SetParametersResult]


@dataclass
class ListRequest(IdlStruct, typename=srv("ListParameters", "Request")):
    client_id: uint64
    sequence_number: int64
    prefixes: sequence[str]
    depth: uint64


@dataclass
class ListParametersResult(IdlStruct, typename=ros("rcl_interfaces", "ListParametersResult")):
    names: sequence[str]
    prefixes: sequence[str]


@dataclass
class ListResponse(IdlStruct, typename=srv("ListParameters", "Response")):
    client_id: uint64
    sequence_number: int64
    result: ListParametersResult


@dataclass
class TruncatedDescribeRequest(IdlStruct, typename=srv("DescribeParameters", "Request")):
    """A describe request whose names promise a million strings and bring none."""
    client_id: uint64
    sequence_number: int64
    name_count: uint32


@dataclass
class TriggerRequest(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    client_id: uint64
    sequence_number: int64
    structure_needs_at_least_one_member: uint8


@dataclass
class TriggerResponse(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    client_id: uint64
    sequence_number: int64
    success: bool
    message: str


CLIENT_ID = 0x0F3D_0F3D_1234_5678


def call(dp, service: str, req_type, resp_type, make_request, sequence_number: int, timeout: float = 30.0):
    """One call of `service` (e.g. /ff3d/describe_parameters): the request sent again every 2 s
    until the answer with its client id and sequence number comes (volatile, as rmw's)."""
    qos = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(10))
    writer = DataWriter(dp, Topic(dp, f"rq{service}Request", req_type), qos=qos)
    reader = DataReader(dp, Topic(dp, f"rr{service}Reply", resp_type), qos=qos)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if writer.get_matched_subscriptions() and reader.get_matched_publications():
            writer.write(make_request(CLIENT_ID, sequence_number))
            resend = time.monotonic() + 2.0
            while time.monotonic() < min(resend, deadline):
                for r in reader.take(N=10):
                    if (r.client_id, r.sequence_number) == (CLIENT_ID, sequence_number):
                        return r
                time.sleep(0.05)
        else:
            time.sleep(0.1)
    return None


def check_parameter_services(dp, ff3d: str, problems: list) -> dict:
    """`ros2 param list`, `describe`, `get` and `set` as a Cyclone DDS ROS 2 install sends them."""
    listed = subprocess.run([ff3d, "params"], check=True, capture_output=True, text=True).stdout
    meaning = {line.split()[0]: line for line in listed.splitlines() if line.strip()}
    declared = set(json.loads(subprocess.run([ff3d, "params", "--json"], check=True, capture_output=True, text=True).stdout)) | {"use_sim_time"}
    listing = call(dp, "/ff3d/list_parameters", ListRequest, ListResponse, lambda c, s: ListRequest(c, s, [], 0), 0)
    if listing is None or set(listing.result.names) != declared:
        problems.append(f"list_parameters answered {listing and sorted(set(listing.result.names) ^ declared)} apart from ff3d params")
    names = ["detect.score_threshold", "topics.lidar"]
    r = call(dp, "/ff3d/describe_parameters", DescribeRequest, DescribeResponse, lambda c, s: DescribeRequest(c, s, names), 1)
    if r is None:
        problems.append("no answer from /ff3d/describe_parameters in rmw_cyclonedds's mapping")
        return {}
    got = {d.name: d for d in r.descriptors}
    if sorted(got) != sorted(names):
        problems.append(f"describe_parameters answered {sorted(got)} for {names}")
        return {}
    for name, read_only in [("detect.score_threshold", False), ("topics.lidar", True)]:
        d = got[name]
        if not d.description or d.description not in meaning.get(name, ""):
            problems.append(f"{name}: description {d.description!r} is not ff3d params' {meaning.get(name)!r}")
        if d.read_only != read_only:
            problems.append(f"{name}: read_only {d.read_only}, expected {read_only}")
    if got["detect.score_threshold"].type != 3 or got["topics.lidar"].type != 4:
        problems.append(f"descriptor types {got['detect.score_threshold'].type}, {got['topics.lidar'].type}: expected 3 (double), 4 (string)")
    ranges = {name: [(r.from_value, r.to_value) for r in got[name].floating_point_range] for name in names}
    if ranges != {"detect.score_threshold": [(0.0, 1.0)], "topics.lidar": []}:
        problems.append(f"descriptor ranges {ranges}: expected 0 to 1 for detect.score_threshold, none for topics.lidar")
    v = call(dp, "/ff3d/get_parameters", GetRequest, GetResponse, lambda c, s: GetRequest(c, s, names), 2)
    if v is None or [(x.type, x.double_value, x.string_value) for x in v.values] != [(3, 0.2, ""), (4, 0.0, "/livox/lidar")]:
        problems.append(f"get_parameters answered {v}")
    value = ParameterValue(4, False, 0, 0.0, "/other/points", [], [], [], [], [])
    s = call(dp, "/ff3d/set_parameters", SetRequest, SetResponse, lambda c, q: SetRequest(c, q, [Parameter("topics.lidar", value)]), 3)
    if s is None or len(s.results) != 1 or s.results[0].successful or "read at start" not in s.results[0].reason:
        problems.append(f"set_parameters of a start-only parameter answered {s}")
    value = ParameterValue(3, False, 0, 0.25, "", [], [], [], [], [])
    ok = call(dp, "/ff3d/set_parameters", SetRequest, SetResponse, lambda c, q: SetRequest(c, q, [Parameter("detect.score_threshold", value)]), 4)
    if ok is None or len(ok.results) != 1 or not ok.results[0].successful:
        problems.append(f"set_parameters of detect.score_threshold 0.25 answered {ok}")
    v = call(dp, "/ff3d/get_parameters", GetRequest, GetResponse, lambda c, q: GetRequest(c, q, ["detect.score_threshold"]), 5)
    if v is None or [x.double_value for x in v.values] != [0.25]:
        problems.append(f"after the set, get_parameters answered {v}")
    v = call(dp, "/ff3d/get_parameters", GetRequest, GetResponse, lambda c, q: GetRequest(c, q, ["detect.score_threshold", "no.such_parameter"]), 7)
    if v is None or v.values:
        problems.append(f"get_parameters of an undeclared name answered {v}, rclcpp answers nothing")
    # A request that cannot be decoded is counted and logged; the next one is answered.
    bad_dp = DomainParticipant(0)
    qos = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(10))
    bad = DataWriter(bad_dp, Topic(bad_dp, "rq/ff3d/describe_parametersRequest", TruncatedDescribeRequest), qos=qos)
    deadline = time.monotonic() + 30.0
    while not bad.get_matched_subscriptions() and time.monotonic() < deadline:
        time.sleep(0.1)
    bad.write(TruncatedDescribeRequest(CLIENT_ID, 100, 1_000_000))
    time.sleep(1.0)
    after = call(dp, "/ff3d/describe_parameters", DescribeRequest, DescribeResponse, lambda c, q: DescribeRequest(c, q, ["detect.score_threshold"]), 6)
    if after is None or len(after.descriptors) != 1:
        problems.append(f"after a truncated request, describe_parameters answered {after}")
    # `ros2 service call /ff3d/reset_map std_srvs/srv/Trigger` from a Cyclone install.
    reset = call(dp, "/ff3d/reset_map", TriggerRequest, TriggerResponse, lambda c, q: TriggerRequest(c, q, 0), 8)
    if reset is None or not reset.success or "cleared" not in reset.message:
        problems.append(f"reset_map answered {reset}")
    return {"listed": len(declared), "described": len(r.descriptors), "refused_set_reason": s.results[0].reason if s and s.results else None,
            "reset_map": reset.message if reset else None}


# --------------------------------------------------------------------- bag -> IDL
def header(h) -> Header:
    return Header(Time(h.stamp.sec, h.stamp.nanosec), h.frame_id)


def pose(p) -> Pose:
    return Pose(Point(p.position.x, p.position.y, p.position.z), Quaternion(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))


def convert(topic: str, m):
    if topic == "/livox/lidar":
        return PointCloud2(header(m.header), m.height, m.width, [PointField(f.name, f.offset, f.datatype, f.count) for f in m.fields],
                           bool(m.is_bigendian), m.point_step, m.row_step, list(bytes(m.data)), bool(m.is_dense))
    if topic == "/camera/color/image_raw":
        return Image(header(m.header), m.height, m.width, m.encoding, m.is_bigendian, m.step, list(bytes(m.data)))
    if topic == "/camera/color/camera_info":
        r = m.roi
        return CameraInfo(header(m.header), m.height, m.width, m.distortion_model, list(m.d), list(m.k), list(m.r), list(m.p), m.binning_x, m.binning_y,
                          RegionOfInterest(r.x_offset, r.y_offset, r.height, r.width, bool(r.do_rectify)))
    if topic == "/camera_pose":
        return PoseStamped(header(m.header), pose(m.pose))
    if topic == "/tf_static":
        return TFMessage([TransformStamped(header(t.header), t.child_frame_id, Transform(Vector3(t.transform.translation.x, t.transform.translation.y, t.transform.translation.z),
                                                                                         Quaternion(t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w)))
                          for t in m.transforms])
    return None


TYPES = {"/livox/lidar": PointCloud2, "/camera/color/image_raw": Image, "/camera/color/camera_info": CameraInfo, "/camera_pose": PoseStamped, "/tf_static": TFMessage}


def centres_of(dets) -> list:
    return [[(d.bbox.center.position.x, d.bbox.center.position.y, d.bbox.center.position.z) for d in a.detections] for a in dets]


def main() -> int:  # noqa: C901 (one linear script)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ff3d", default="target/release/ff3d")
    ap.add_argument("--bag", default="bags/orchard_demo.mcap")
    ap.add_argument("--timeout", type=float, default=90.0)
    args = ap.parse_args()
    problems = []

    # What replay gives, decoded by mcap-ros2-support.
    out = os.path.join(tempfile.mkdtemp(), "replay.mcap")
    subprocess.run([args.ff3d, "replay", args.bag, "--out", out, "--outputs-only", "--json"], check=True, stdout=subprocess.DEVNULL)
    expected = [m.ros_msg for m in read_ros2_messages(out, topics=["/ff3d/detections"])]

    started_at = time.time()
    node = subprocess.Popen([args.ff3d, "node"], stderr=subprocess.PIPE, text=True, env=dict(os.environ, RMW_IMPLEMENTATION="rmw_cyclonedds_cpp"))
    rosout: list = []
    rosout_reader = None
    try:
        dp = DomainParticipant(0)
        reliable = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.History.KeepLast(10))
        latched = Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
        det_reader = DataReader(dp, Topic(dp, "rt/ff3d/detections", Detection3DArray), qos=reliable)
        marker_reader = DataReader(dp, Topic(dp, "rt/ff3d/markers", MarkerArray), qos=reliable)
        obstacle_reader = DataReader(dp, Topic(dp, "rt/ff3d/obstacle_markers", MarkerArray), qos=reliable)
        writers = {t: DataWriter(dp, Topic(dp, "rt" + t, ty), qos=latched if t == "/tf_static" else reliable) for t, ty in TYPES.items()}
        messages = [(m.channel.topic, m.log_time_ns, convert(m.channel.topic, m.ros_msg)) for m in read_ros2_messages(args.bag, topics=list(TYPES))]
        # Wait until the node (it loads its weights and probes for a GPU first) has matched
        # every input writer and the output readers: volatile data sent before is lost.
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            if all(w.get_matched_subscriptions() for w in writers.values()) and det_reader.get_matched_publications() and marker_reader.get_matched_publications() and obstacle_reader.get_matched_publications():
                break
            time.sleep(0.1)
        else:
            problems.append("the node's subscriptions and publications were not discovered within 60 s")
        time.sleep(0.5)
        # As rqt_console subscribes (rcl's rosout QoS), once the node is up and has logged its
        # start-up line: a late reader.
        rosout_reader = DataReader(dp, Topic(dp, "rt/rosout", Log), qos=Qos(Policy.Reliability.Reliable(1_000_000_000), Policy.Durability.TransientLocal, Policy.History.KeepLast(1000)))
        t0 = messages[0][1]
        start = time.monotonic()
        for topic, log_ns, msg in messages:
            due = (log_ns - t0) * 1e-9 * 0.5  # twice the recorded speed
            time.sleep(max(0.0, due - (time.monotonic() - start)))
            writers[topic].write(msg)
        dets: list = []
        markers: list = []
        obstacles: list = []
        deadline = time.monotonic() + args.timeout
        while (len(dets) < len(expected) or not markers or not obstacles) and time.monotonic() < deadline:
            dets.extend(det_reader.take(N=10))
            markers.extend(marker_reader.take(N=10))
            obstacles.extend(obstacle_reader.take(N=10))
            rosout.extend(rosout_reader.take(N=100))
            time.sleep(0.05)
        if len(dets) != len(expected):
            problems.append(f"received {len(dets)} Detection3DArray, expected {len(expected)}")
        else:
            got, want = centres_of(dets), centres_of(expected)
            if got != want:
                problems.append(f"detections differ from replay: {got} vs {want}")
            for a in dets:
                for d in a.detections:
                    if d.results[0].hypothesis.class_id != "apple" or not d.bbox.size.x > 0:
                        problems.append(f"malformed detection {d}")
                if a.header.frame_id != "camera_color_optical_frame":
                    problems.append(f"detections in frame {a.header.frame_id!r}")
        if not markers:
            problems.append("no MarkerArray received")
        else:
            mk = markers[-1].markers
            if mk[0].action != 3:
                problems.append("the first marker is not DELETEALL")
            if not {"fruits", "nbv"} <= {m.ns for m in mk}:
                problems.append(f"marker namespaces {sorted({m.ns for m in mk})}")
        if not obstacles:
            problems.append("no obstacle MarkerArray received")
        else:
            ob = obstacles[-1].markers
            if ob[0].action != 3 or len(ob) < 2 or {m.ns for m in ob[1:]} != {"obstacles"}:
                problems.append(f"obstacle markers: first action {ob[0].action}, {len(ob)} markers, namespaces {sorted({m.ns for m in ob})}")
        parameters = check_parameter_services(dp, args.ff3d, problems)
        summary = {"detection_arrays": len(dets), "detections": sum(len(a.detections) for a in dets), "marker_arrays": len(markers),
                   "markers_last": len(markers[-1].markers) if markers else 0,
                   "obstacle_marker_arrays": len(obstacles), "obstacle_markers_last": len(obstacles[-1].markers) if obstacles else 0, "parameter_services": parameters}
    finally:
        node.send_signal(signal.SIGINT)
        try:
            _, err = node.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            node.kill()
            _, err = node.communicate()
        if rosout_reader is not None:
            rosout.extend(rosout_reader.take(N=1000))
    if "parameter request failed (1 so far): describe_parameters: unreadable request" not in err:
        problems.append("the node did not report the truncated describe_parameters request")
    summary["rosout_lines"] = check_rosout(rosout, err, started_at, problems)
    summary["problems"] = problems
    print(json.dumps(summary))
    if problems:
        sys.stderr.write(err)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
