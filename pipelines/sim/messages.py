"""ROS 2 message types of a sample log: schemas (ros2msg text with dependencies) and CDR
encoding through rosbags' typestore, plus the project's own ``nav2goal_msgs/msg/Action``."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pipelines.sim.camera import intrinsics
from pipelines.sim.config import CameraConfig

__all__ = ["ACTION_MSGDEF", "TOPICS", "MessageFactory"]

ACTION_MSGDEF = "std_msgs/Header header\nint8 yaw_class\nint8 pitch_class\nstring source\n"

#: topic -> (ROS 2 type, event kind)
TOPICS: dict[str, tuple[str, str]] = {
    "/front/image/compressed": ("sensor_msgs/msg/CompressedImage", "front"),
    "/down/image/compressed": ("sensor_msgs/msg/CompressedImage", "down"),
    "/front/camera_info": ("sensor_msgs/msg/CameraInfo", "camera_info"),
    "/down/camera_info": ("sensor_msgs/msg/CameraInfo", "camera_info"),
    "/imu/data": ("sensor_msgs/msg/Imu", "imu"),
    "/pressure": ("sensor_msgs/msg/FluidPressure", "pressure"),
    "/sonar/range": ("sensor_msgs/msg/Range", "sonar"),
    "/mag": ("sensor_msgs/msg/MagneticField", "mag"),
    "/cmd/action": ("nav2goal_msgs/msg/Action", "action"),
    "/onboard/odom": ("nav_msgs/msg/Odometry", "odom"),
    "/ground_truth/pose": ("geometry_msgs/msg/PoseStamped", "ground_truth"),
}


@lru_cache(maxsize=1)
def _typestore() -> Any:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(ACTION_MSGDEF, "nav2goal_msgs/msg/Action"))
    return ts


class MessageFactory:
    """Builds and CDR-encodes every message of a log."""

    def __init__(
        self,
        front: CameraConfig,
        down: CameraConfig,
        sonar_half_angle_deg: float,
        sonar_max_range_m: float,
        noise_var: dict[str, float],
    ) -> None:
        self.ts = _typestore()
        T = self.ts.types
        self.T = T
        self.cams = {"front": front, "down": down}
        self.fov = 2 * math.radians(sonar_half_angle_deg)
        self.max_range = sonar_max_range_m
        self.var = noise_var
        self._zeros9 = np.zeros(9)
        self._imu_ocov = np.array([-1.0] + [0.0] * 8)  # orientation not provided (REP 145)
        self._gcov = np.diag([noise_var["gyro"]] * 3).ravel()
        self._acov = np.diag([noise_var["accel"]] * 3).ravel()
        self._mcov = np.diag([noise_var["mag"]] * 3).ravel()
        self._odom_cov = np.diag([0.5, 0.5, 0.05, 0.01, 0.01, 0.05]).ravel()
        self._twist_cov = np.diag([0.1, 0.1, 0.1, 0.01, 0.01, 0.01]).ravel()

    def msgdef(self, typename: str) -> str:
        text: str = self.ts.generate_msgdef(typename, ros_version=2)[0]
        return text

    def _header(self, t_ns: int, frame: str) -> Any:
        T = self.T
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id=frame,
        )

    def encode(self, topic: str, kind: str, t_ns: int, d: dict[str, Any]) -> bytes:
        T = self.T
        V3 = T["geometry_msgs/msg/Vector3"]
        if kind == "imu":
            g, a = d["gyro"], d["accel"]
            msg = T["sensor_msgs/msg/Imu"](
                header=self._header(t_ns, "base_link"),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=self._imu_ocov,
                angular_velocity=V3(x=float(g[0]), y=float(g[1]), z=float(g[2])),
                angular_velocity_covariance=self._gcov,
                linear_acceleration=V3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                linear_acceleration_covariance=self._acov,
            )
            typ = "sensor_msgs/msg/Imu"
        elif kind == "ground_truth":
            p, q = d["position"], d["q"]
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=self._header(t_ns, "world"), pose=self._pose(p, q)
            )
            typ = "geometry_msgs/msg/PoseStamped"
        elif kind == "odom":
            p, q = d["position"], d["q"]
            PWC = T["geometry_msgs/msg/PoseWithCovariance"]
            TWC = T["geometry_msgs/msg/TwistWithCovariance"]
            msg = T["nav_msgs/msg/Odometry"](
                header=self._header(t_ns, "odom"),
                child_frame_id="base_link",
                pose=PWC(pose=self._pose(p, q), covariance=self._odom_cov),
                twist=TWC(
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=V3(x=float(d["speed"]), y=0.0, z=0.0),
                        angular=V3(x=0.0, y=0.0, z=0.0),
                    ),
                    covariance=self._twist_cov,
                ),
            )
            typ = "nav_msgs/msg/Odometry"
        elif kind == "mag":
            m = d["field"]
            msg = T["sensor_msgs/msg/MagneticField"](
                header=self._header(t_ns, "base_link"),
                magnetic_field=V3(x=float(m[0]), y=float(m[1]), z=float(m[2])),
                magnetic_field_covariance=self._mcov,
            )
            typ = "sensor_msgs/msg/MagneticField"
        elif kind == "pressure":
            msg = T["sensor_msgs/msg/FluidPressure"](
                header=self._header(t_ns, "base_link"),
                fluid_pressure=float(d["pa"]),
                variance=self.var["pressure"],
            )
            typ = "sensor_msgs/msg/FluidPressure"
        elif kind == "sonar":
            msg = T["sensor_msgs/msg/Range"](
                header=self._header(t_ns, "sonar"),
                radiation_type=0,  # ULTRASOUND
                field_of_view=self.fov,
                min_range=0.1,
                max_range=self.max_range,
                range=float(d["range"]),
            )
            typ = "sensor_msgs/msg/Range"
        elif kind in ("front", "down"):
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=self._header(t_ns, f"{kind}_camera"),
                format="jpeg",
                data=np.frombuffer(d["jpeg"], dtype=np.uint8),
            )
            typ = "sensor_msgs/msg/CompressedImage"
        elif kind == "camera_info":
            cam = topic.split("/")[1]
            msg = self._camera_info(cam, t_ns)
            typ = "sensor_msgs/msg/CameraInfo"
        elif kind == "action":
            msg = T["nav2goal_msgs/msg/Action"](
                header=self._header(t_ns, "base_link"),
                yaw_class=int(d["yaw"]),
                pitch_class=int(d["pitch"]),
                source=str(d["source"]),
            )
            typ = "nav2goal_msgs/msg/Action"
        else:
            raise KeyError(kind)
        return bytes(self.ts.serialize_cdr(msg, typ))

    def _pose(self, p: np.ndarray, q: tuple[float, float, float, float]) -> Any:
        T = self.T
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])
            ),
        )

    def _camera_info(self, cam: str, t_ns: int) -> Any:
        T = self.T
        c = self.cams[cam]
        fx, fy, cx, cy = intrinsics(c)
        return T["sensor_msgs/msg/CameraInfo"](
            header=self._header(t_ns, f"{cam}_camera"),
            height=c.height,
            width=c.width,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64),
            r=np.eye(3).ravel(),
            p=np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64),
            binning_x=0,
            binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )
