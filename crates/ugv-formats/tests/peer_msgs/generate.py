#!/usr/bin/env python3
"""Regenerates messages.json: messages serialized by a peer library (rosbags), with the
definition text rosbags would store in a bag / MCAP and the values rosbags reads back.

The Rust test `tests/msg_peers.rs` decodes every case with ugv-formats' typed and dynamic
decoders and compares. Run from the repository root:

    /work/venv-peers/bin/python crates/ugv-formats/tests/peer_msgs/generate.py

(venv: python3 -m venv /work/venv-peers && /work/venv-peers/bin/pip install -r
 ../shared/peers/requirements-peers.txt). Output is deterministic.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

OUT = Path(__file__).with_name('messages.json')

# Types rosbags' stores lack, in each ROS version's own spelling.
VELODYNE_ROS1 = {
    'velodyne_msgs/msg/VelodynePacket': 'time stamp\nuint8[1206] data\n',
    'velodyne_msgs/msg/VelodyneScan': 'Header header\nVelodynePacket[] packets\n',
    'tf2_msgs/msg/TFMessage': 'geometry_msgs/TransformStamped[] transforms\n',
}
VELODYNE_ROS2 = {
    'velodyne_msgs/msg/VelodynePacket': 'builtin_interfaces/Time stamp\nuint8[1206] data\n',
    'velodyne_msgs/msg/VelodyneScan': 'std_msgs/Header header\nVelodynePacket[] packets\n',
}

# A type exercising every field kind of the dynamic decoder (ROS1 spelling).
EVERYTHING_ROS1 = """# Every field kind the dynamic decoder handles.
int32 ANSWER=42
string GREETING=hello # not a comment
Header header
bool flag
byte b
char c
int8 i8
uint8 u8
time[2] stamps
float64[] empty_doubles
uint8 after_empty
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64
string s
uint8[] blob
uint8[4] fixed_blob
int16[3] shorts
float64[] doubles
string[] names
string[2] fixed_names
Inner[] inners
Inner[2] two_inners
Inner one
time t
duration d
"""
# The same in ROS2 spelling, with defaults, bounds and comments.
EVERYTHING_ROS2 = """# Every field kind the dynamic decoder handles.
int32 ANSWER=42
string GREETING="hello"
std_msgs/Header header
bool flag true  # a default
byte b
char c
int8 i8 -5
uint8 u8
builtin_interfaces/Time[2] stamps
float64[] empty_doubles
uint8 after_empty
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64 1.5
string s "default # not a comment"
uint8[] blob
uint8[4] fixed_blob
int16[3] shorts
float64[<=4] doubles
string<=10[] names
string<=5[2] fixed_names
Inner[] inners
Inner[2] two_inners
Inner one
builtin_interfaces/Time t
builtin_interfaces/Duration d
"""
INNER = 'uint8 tag\nfloat64 value\nstring label\nint64[] ids\n'


def stores():
    """ROS1 Noetic and ROS2 Humble typestores with the extra types registered."""
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    add = {}
    for name, text in VELODYNE_ROS1.items():
        add.update(get_types_from_msg(text, name))
    add.update(get_types_from_msg(EVERYTHING_ROS1, 'ugv_test/msg/Everything'))
    add.update(get_types_from_msg(INNER, 'ugv_test/msg/Inner'))
    ros1.register(add)
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    add = {}
    for name, text in VELODYNE_ROS2.items():
        add.update(get_types_from_msg(text, name))
    add.update(get_types_from_msg(EVERYTHING_ROS2, 'ugv_test/msg/Everything'))
    add.update(get_types_from_msg(INNER, 'ugv_test/msg/Inner'))
    ros2.register(add)
    return ros1, ros2


class Builder:
    """Builds messages of one typestore with distinctive values."""

    def __init__(self, ts, ros1: bool):
        self.ts = ts
        self.ros1 = ros1
        self.n = 0

    def t(self, name):
        return self.ts.types[name]

    def time(self, sec, nsec):
        return self.t('builtin_interfaces/msg/Time')(sec=sec, nanosec=nsec)

    def header(self, frame):
        self.n += 1
        # ROS1 time is unsigned; ROS2 stamps may be negative.
        sec = 1_700_000_000 + self.n if self.ros1 else -1_000 - self.n
        stamp = self.time(sec, 100_000_000 + 7 * self.n)
        if self.ros1:
            return self.t('std_msgs/msg/Header')(seq=1000 + self.n, stamp=stamp, frame_id=frame)
        return self.t('std_msgs/msg/Header')(stamp=stamp, frame_id=frame)

    def vec(self, x, y, z, kind='Vector3'):
        return self.t(f'geometry_msgs/msg/{kind}')(x=x, y=y, z=z)

    def quat(self, k):
        return self.t('geometry_msgs/msg/Quaternion')(x=0.1 * k, y=-0.2 * k, z=0.3, w=0.9)

    def pose(self, k):
        return self.t('geometry_msgs/msg/Pose')(position=self.vec(k, -k, 2.5 * k, 'Point'), orientation=self.quat(k))

    def twist(self, k):
        return self.t('geometry_msgs/msg/Twist')(linear=self.vec(k, 0.5, -0.25), angular=self.vec(-1.0, 2.0, k))

    def transform_stamped(self, k, frame, child):
        tf = self.t('geometry_msgs/msg/Transform')(translation=self.vec(k, 2 * k, -3 * k), rotation=self.quat(k))
        return self.t('geometry_msgs/msg/TransformStamped')(header=self.header(frame), child_frame_id=child, transform=tf)

    def messages(self):
        """(type name, typed kind or None, message)."""
        cov = lambda n, base: np.arange(n, dtype=np.float64) * 0.25 + base  # noqa: E731
        ci_fields = ('D', 'K', 'R', 'P') if self.ros1 else ('d', 'k', 'r', 'p')
        sm = lambda name: self.t(f'sensor_msgs/msg/{name}')  # noqa: E731
        out = []
        out.append(('sensor_msgs/msg/Image', 'Image', sm('Image')(
            header=self.header('camera_optical'), height=2, width=3, encoding='rgb8', is_bigendian=0, step=9,
            data=np.arange(18, dtype=np.uint8) * 13)))
        out.append(('sensor_msgs/msg/Image', 'Image', sm('Image')(
            header=self.header(''), height=0, width=0, encoding='', is_bigendian=1, step=0,
            data=np.zeros(0, dtype=np.uint8))))
        out.append(('sensor_msgs/msg/CompressedImage', 'CompressedImage', sm('CompressedImage')(
            header=self.header('cam'), format='jpeg', data=np.array([0xff, 0xd8, 0xff, 0xe0, 0, 1], dtype=np.uint8))))
        fields = [sm('PointField')(name=n, offset=o, datatype=d, count=c)
                  for n, o, d, c in (('x', 0, 7, 1), ('y', 4, 7, 1), ('z', 8, 7, 1), ('intensity', 12, 2, 1))]
        out.append(('sensor_msgs/msg/PointCloud2', 'PointCloud2', sm('PointCloud2')(
            header=self.header('velodyne'), height=1, width=3, fields=fields, is_bigendian=False, point_step=13,
            row_step=39, data=np.arange(39, dtype=np.uint8), is_dense=True)))
        out.append(('sensor_msgs/msg/Imu', 'Imu', sm('Imu')(
            header=self.header('imu_link'), orientation=self.quat(2), orientation_covariance=cov(9, -1.0),
            angular_velocity=self.vec(0.01, -0.02, 0.03), angular_velocity_covariance=cov(9, 10.0),
            linear_acceleration=self.vec(0.1, 0.2, 9.81), linear_acceleration_covariance=cov(9, 100.0))))
        roi = sm('RegionOfInterest')(x_offset=1, y_offset=2, height=3, width=4, do_rectify=True)
        ci = dict(zip(ci_fields, (np.array([-0.28, 0.07, 0.0001, -0.0002, 0.0]), cov(9, 1.0), cov(9, 2.0), cov(12, 3.0))))
        out.append(('sensor_msgs/msg/CameraInfo', 'CameraInfo', sm('CameraInfo')(
            header=self.header('camera'), height=480, width=640, distortion_model='plumb_bob', binning_x=1,
            binning_y=2, roi=roi, **ci)))
        ci = dict(zip(ci_fields, (np.zeros(0), cov(9, -5.0), cov(9, -6.0), cov(12, -7.0))))
        out.append(('sensor_msgs/msg/CameraInfo', 'CameraInfo', sm('CameraInfo')(
            header=self.header(''), height=1, width=1, distortion_model='', binning_x=0, binning_y=0, roi=roi, **ci)))
        out.append(('sensor_msgs/msg/NavSatFix', 'NavSatFix', sm('NavSatFix')(
            header=self.header('gps'), status=sm('NavSatStatus')(status=-1, service=9), latitude=48.137154,
            longitude=-11.576124, altitude=519.25, position_covariance=cov(9, 0.5), position_covariance_type=2)))
        packet = self.t('velodyne_msgs/msg/VelodynePacket')
        packets = [packet(stamp=self.time(1_600_000_000 + i, 999_999_999 - i),
                          data=((np.arange(1206) * (i + 3)) % 251).astype(np.uint8)) for i in range(2)]
        out.append(('velodyne_msgs/msg/VelodyneScan', 'VelodyneScan', self.t('velodyne_msgs/msg/VelodyneScan')(
            header=self.header('velodyne'), packets=packets)))
        out.append(('velodyne_msgs/msg/VelodyneScan', 'VelodyneScan', self.t('velodyne_msgs/msg/VelodyneScan')(
            header=self.header('velodyne'), packets=[])))
        gm = lambda name: self.t(f'geometry_msgs/msg/{name}')  # noqa: E731
        out.append(('nav_msgs/msg/Odometry', 'Odometry', self.t('nav_msgs/msg/Odometry')(
            header=self.header('odom'), child_frame_id='base_link',
            pose=gm('PoseWithCovariance')(pose=self.pose(3.0), covariance=cov(36, -4.0)),
            twist=gm('TwistWithCovariance')(twist=self.twist(1.5), covariance=cov(36, 7.0)))))
        out.append(('geometry_msgs/msg/PoseStamped', 'PoseStamped', gm('PoseStamped')(
            header=self.header('map'), pose=self.pose(-1.25))))
        out.append(('geometry_msgs/msg/PoseWithCovarianceStamped', 'PoseWithCovarianceStamped',
                    gm('PoseWithCovarianceStamped')(header=self.header('map'), pose=gm('PoseWithCovariance')(
                        pose=self.pose(4.5), covariance=cov(36, 0.125)))))
        out.append(('geometry_msgs/msg/Twist', 'Twist', self.twist(-2.0)))
        out.append(('geometry_msgs/msg/TwistStamped', 'TwistStamped', gm('TwistStamped')(
            header=self.header('base_link'), twist=self.twist(0.75))))
        out.append(('tf2_msgs/msg/TFMessage', 'Tf', self.t('tf2_msgs/msg/TFMessage')(transforms=[
            self.transform_stamped(1.0, 'map', 'odom'), self.transform_stamped(2.0, 'odom', 'base_link'),
            self.transform_stamped(3.0, 'base_link', '')])))
        out.append(('tf2_msgs/msg/TFMessage', 'Tf', self.t('tf2_msgs/msg/TFMessage')(transforms=[])))
        out.append(('std_msgs/msg/Float32', 'Float32', self.t('std_msgs/msg/Float32')(data=-3.1415927)))
        out.append(('std_msgs/msg/Float64', 'Float64', self.t('std_msgs/msg/Float64')(data=2.718281828459045e-7)))
        # Dynamic only.
        out.append(('sensor_msgs/msg/MagneticField', None, sm('MagneticField')(
            header=self.header('mag'), magnetic_field=self.vec(2e-5, -3e-5, 4e-5), magnetic_field_covariance=cov(9, 0.0))))
        out.append(('std_msgs/msg/String', None, self.t('std_msgs/msg/String')(data='grüße, robot')))
        out.append(('ugv_test/msg/Everything', None, self.everything()))
        if not self.ros1:
            out.append(('rcl_interfaces/msg/Log', None, self.t('rcl_interfaces/msg/Log')(
                stamp=self.time(-7, 8), level=20, name='node', msg='hello', file='a.cpp', function='f', line=42)))
        return out

    def everything(self):
        inner = self.t('ugv_test/msg/Inner')
        mk = lambda k: inner(tag=k, value=k * 0.5, label=f'inner{k}', ids=np.array([k, -k, 2**40], dtype=np.int64))  # noqa: E731
        return self.t('ugv_test/msg/Everything')(
            header=self.header('everything'), flag=True, b=100, c=ord('x'), i8=-128, u8=255,
            stamps=[self.time(1, 2), self.time(3, 999_999_999)], empty_doubles=np.zeros(0, dtype=np.float64),
            after_empty=77, i16=-32768,
            u16=65535, i32=-2_000_000_000, u32=4_000_000_000, i64=-(2**62), u64=2**64 - 1, f32=0.15625,
            f64=-1e-300, s='', blob=np.array([1, 2, 3], dtype=np.uint8),
            fixed_blob=np.array([9, 8, 7, 6], dtype=np.uint8), shorts=np.array([-1, 0, 1], dtype=np.int16),
            doubles=np.array([0.5, -0.25], dtype=np.float64), names=['a', '', 'ccc'], fixed_names=['x', 'yy'],
            inners=[mk(1), mk(2), mk(3)], two_inners=[mk(4), mk(5)], one=mk(6),
            t=self.time(123, 456),
            d=self.t('builtin_interfaces/msg/Duration')(sec=-3, nanosec=250))


def to_json(ts, v):
    """A message as plain JSON: structs as objects of their serialized fields (constants
    left out, order kept), uint8 arrays as hex."""
    if dataclasses.is_dataclass(v):
        names = [name for name, _ in ts.fielddefs[v.__msgtype__][1]]
        return {name: to_json(ts, getattr(v, name)) for name in names}
    if isinstance(v, np.ndarray):
        if v.dtype == np.uint8:
            return {'$bytes': v.tobytes().hex()}
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [to_json(ts, x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def ros2_definition(ts, typename: str) -> str:
    """The ros2msg text rosbags writes into MCAP schemas; the test type keeps its own text."""
    if typename == 'ugv_test/msg/Everything':
        return EVERYTHING_ROS2 + '=' * 80 + '\nMSG: ugv_test/msg/Inner\n' + INNER
    text, _ = ts.generate_msgdef(typename, ros_version=2)
    return text


def main():
    ros1, ros2 = stores()
    cases = []
    for ts, ros1_flavor in ((ros1, True), (ros2, False)):
        for typename, typed, msg in Builder(ts, ros1_flavor).messages():
            if ros1_flavor:
                definition, md5 = ts.generate_msgdef(typename)
                variants = [('ros1', None, bytes(ts.serialize_ros1(msg, typename)))]
            else:
                definition, md5 = ros2_definition(ts, typename), None
                variants = [('cdr', le, bytes(ts.serialize_cdr(msg, typename, little_endian=le)))
                            for le in (True, False)]
            for encoding, le, data in variants:
                back = ts.deserialize_ros1(data, typename) if encoding == 'ros1' else ts.deserialize_cdr(data, typename)
                cases.append({
                    'name': f'{typename} {encoding}{"" if le is None else ("-le" if le else "-be")}',
                    'msg_type': typename,
                    'typed': typed,
                    'encoding': encoding,
                    'definition_format': 'ros1msg' if encoding == 'ros1' else 'ros2msg',
                    'definition': definition,
                    'md5sum': md5,
                    'data_hex': data.hex(),
                    'expected': to_json(ts, back),
                })
    doc = {
        'generator': 'crates/ugv-formats/tests/peer_msgs/generate.py',
        'peer': f'rosbags {importlib.metadata.version("rosbags")}',
        'cases': cases,
    }
    OUT.write_text(json.dumps(doc, indent=1, ensure_ascii=False) + '\n')
    print(f'{OUT}: {len(cases)} cases, {OUT.stat().st_size} bytes')


if __name__ == '__main__':
    main()
