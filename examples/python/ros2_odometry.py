"""A navigator's solution as ROS 2 `nav_msgs/msg/Odometry`, published the way
`rmw_zenoh` (ROS 2's Zenoh middleware) does, for nav-eval `--ros2-odometry TOPIC` to
score (docs/protocol.md#ros2). py_sins.py uses it with `--ros2-odometry`; a ROS 2
navigator on rmw_zenoh publishes the same by itself.

What nav-eval reads, and what this module writes:
  key         <domain>/<topic>/nav_msgs::msg::dds_::Odometry_/<type hash>
  payload     the message in CDR (serialised by the `rosbags` type store, PyPI)
  attachment  sequence number, publication time (ns, Unix), 16, the publisher's GID
  stamp       the sample's nominal time: plan start (Unix, ns) + t_k in realtime pacing,
              t_k since the epoch in fast pacing (as imu-emu stamps its ROS 2 IMU)
  pose        the position in the local east-north-up frame at the table's site
              (header.frame_id "enu") and the attitude nav_from_body
  twist       the velocity in the IMU's axes (child_frame_id "imu")
"""
import math
import os
import struct
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

A_M = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)

ODOMETRY = "nav_msgs/msg/Odometry"
DDS_NAME = "nav_msgs::msg::dds_::Odometry_"
# rmw_zenoh's QoS of a publisher: reliable, volatile, keep last 10.
QOS = "::,10:,:,:,,"


def ecef(lat, lon, h):
    """WGS-84 Earth-fixed coordinates of a geodetic point."""
    n = A_M / math.sqrt(1.0 - E2 * math.sin(lat) ** 2)
    return (
        (n + h) * math.cos(lat) * math.cos(lon),
        (n + h) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - E2) + h) * math.sin(lat),
    )


def enu_rows(lat, lon):
    """The east, north and up unit vectors at (lat, lon), in Earth-fixed axes."""
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return ((-so, co, 0.0), (-sl * co, -sl * so, cl), (cl * co, cl * so, sl))


def rotate_to_body(q, v):
    """v (ENU) in the body axes: q* v q for q = nav_from_body (w, x, y, z)."""
    w, x, y, z = q
    # The rotation matrix of q, transposed.
    r = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )
    return tuple(sum(r[j][i] * v[j] for j in range(3)) for i in range(3))


class OdometryPublisher:
    def __init__(self, session, domain, topic, node, site, origin_ns):
        self.ts = get_typestore(Stores.ROS2_JAZZY)
        self.t = self.ts.types
        type_hash = self.ts.hash_rihs01(ODOMETRY)
        bare = topic.strip("/")
        self.key = f"{domain}/{bare}/{DDS_NAME}/{type_hash}"
        self.pub = session.declare_publisher(
            self.key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        zid = str(session.info.zid())
        self.tokens = [
            session.liveliness().declare_token(f"@ros2_lv/{domain}/{zid}/0/0/NN/%/%/{node}"),
            session.liveliness().declare_token(
                f"@ros2_lv/{domain}/{zid}/0/10/MP/%/%/{node}/%{bare.replace('/', '%')}"
                f"/{DDS_NAME}/{type_hash}/{QOS}"
            ),
        ]
        self.gid = os.urandom(16)
        self.seq = 0
        self.lat0, self.lon0, self.h0 = site
        self.origin = ecef(*site)
        self.rows = enu_rows(self.lat0, self.lon0)
        self.origin_ns = origin_ns
        self.zero36 = np.zeros(36, dtype=np.float64)

    def publish(self, t_ns, lat, lon, h, v_enu, q):
        """One solution: at plan time t_ns, geodetic position, ENU velocity, q (w, x, y, z)."""
        t = self.t
        d = [a - b for a, b in zip(ecef(lat, lon, h), self.origin)]
        e, n, u = (sum(r[i] * d[i] for i in range(3)) for r in self.rows)
        vb = rotate_to_body(q, v_enu)
        stamp = self.origin_ns + t_ns
        msg = t[ODOMETRY](
            header=t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](
                    sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000
                ),
                frame_id="enu",
            ),
            child_frame_id="imu",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=e, y=n, z=u),
                    orientation=t["geometry_msgs/msg/Quaternion"](
                        x=q[1], y=q[2], z=q[3], w=q[0]
                    ),
                ),
                covariance=self.zero36,
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](
                    linear=t["geometry_msgs/msg/Vector3"](x=vb[0], y=vb[1], z=vb[2]),
                    angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                ),
                covariance=self.zero36,
            ),
        )
        self.seq += 1
        attachment = struct.pack("<qqB", self.seq, time.time_ns(), 16) + self.gid
        self.pub.put(bytes(self.ts.serialize_cdr(msg, ODOMETRY)), attachment=attachment)

    def matching(self):
        return self.pub.matching_status.matching

    def close(self):
        for tok in self.tokens:
            tok.undeclare()
        self.pub.undeclare()
