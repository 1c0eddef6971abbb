"""TF -> the camera mount, against chains like the ones real drivers publish, and the TF buffer's lookups."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from canonnav.ros.transforms import (
    OPTICAL_TO_BODY,
    Mount,
    Transform,
    TransformBuffer,
    TransformError,
    mount_from_transform,
    transform_from_mount,
)
from canonnav.sim.camera import camera_axes

OPTICAL_Q = (-0.5, 0.5, -0.5, 0.5)  # what realsense2_camera and zed_wrapper publish: *_frame -> *_optical_frame


def _t(xyz=(0.0, 0.0, 0.0), rpy_deg=(0.0, 0.0, 0.0), quat=None) -> Transform:
    """A transform from a translation and (roll, pitch, yaw) as URDF writes them (fixed-axis XYZ = Rz Ry Rx)."""
    q = quat if quat is not None else Rotation.from_euler("xyz", rpy_deg, degrees=True).as_quat()
    return Transform.from_quaternion(q, xyz)


def _buffer(chain) -> TransformBuffer:
    tf = TransformBuffer()
    for parent, child, t in chain:
        tf.set_transform(parent, child, 0, t, static=True)
    return tf


def test_the_published_optical_rotation_is_optical_to_body():
    """The quaternion drivers publish from camera_*_frame to camera_*_optical_frame maps optical axes to body
    axes: optical z (forward) -> body x, optical x (right) -> body -y, optical y (down) -> body -z."""
    r = _t(quat=OPTICAL_Q).rotation
    np.testing.assert_allclose(r, OPTICAL_TO_BODY, atol=1e-15)
    np.testing.assert_allclose(r @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, -1], atol=1e-15)


def test_a_camera_pitched_15_down_written_by_hand():
    """0.6 m up, 0.3 m ahead, looking 15 deg below the horizon: the optical axes in base_link by hand."""
    p = math.radians(15.0)
    forward, right = np.array([math.cos(p), 0.0, -math.sin(p)]), np.array([0.0, -1.0, 0.0])
    down = np.cross(forward, right)  # optical z x optical x = optical y
    np.testing.assert_allclose(down, [-math.sin(p), 0.0, -math.cos(p)], atol=1e-15)
    base_from_optical = Transform(np.stack([right, down, forward], axis=1), np.array([0.3, 0.0, 0.6]))
    mount = mount_from_transform(base_from_optical)
    assert mount.pitch_deg == pytest.approx(15.0, abs=1e-12)
    assert (mount.roll_deg, mount.yaw_deg) == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12))
    assert (mount.height_m, mount.x_m, mount.y_m) == (0.6, 0.3, 0.0)


def test_a_realsense_chain():
    """base_link -> camera_link (URDF rpy, pitched 15 deg down, 0.3 m ahead, 0.6 m up) -> camera_color_frame
    (0.015 m left) -> camera_color_optical_frame: the colour imager's centre and the mount's angles."""
    tf = _buffer([("base_link", "camera_link", _t((0.3, 0.0, 0.6), (0.0, 15.0, 0.0))),
                  ("camera_link", "camera_color_frame", _t((0.0, 0.015, 0.0))),
                  ("camera_color_frame", "camera_color_optical_frame", _t(quat=OPTICAL_Q))])
    mount = mount_from_transform(tf.lookup("base_link", "camera_color_optical_frame", 0))
    assert mount.pitch_deg == pytest.approx(15.0, abs=1e-12)
    assert abs(mount.roll_deg) < 1e-12 and abs(mount.yaw_deg) < 1e-12
    assert (mount.x_m, mount.y_m, mount.height_m) == pytest.approx((0.3, 0.015, 0.6), abs=1e-15)
    # the body-convention frame above it, named as such, gives the same mount
    body = mount_from_transform(tf.lookup("base_link", "camera_color_frame", 0), convention="body")
    np.testing.assert_allclose(list(vars(body).values()), list(vars(mount).values()), atol=1e-12)


def test_a_zed_chain_rolled_and_yawed_matches_the_simulators_camera():
    """A ZED-style chain (zed_camera_link -> zed_camera_center -> zed_left_camera_frame -> optical) rolled 4 deg,
    yawed 10 deg left, pitched 12 deg down: the optical axes from TF equal the simulator's camera (its
    ``camera_axes``, checked against rendering) built from the derived angles."""
    tf = _buffer([("base_footprint", "base_link", _t((0.0, 0.0, 0.12))),
                  ("base_link", "zed_camera_link", _t((0.25, 0.0, 0.4), (4.0, 12.0, 10.0))),
                  ("zed_camera_link", "zed_camera_center", _t((0.0, 0.0, 0.015))),
                  ("zed_camera_center", "zed_left_camera_frame", _t((0.0, 0.06, 0.0))),
                  ("zed_left_camera_frame", "zed_left_camera_optical_frame", _t(quat=OPTICAL_Q))])
    t = tf.lookup("base_footprint", "zed_left_camera_optical_frame", 0)
    mount = mount_from_transform(t)
    assert (mount.roll_deg, mount.pitch_deg, mount.yaw_deg) == pytest.approx((4.0, 12.0, 10.0), abs=1e-9)
    rows = camera_axes(0.0, mount.pitch_deg, mount.roll_deg, mount.yaw_deg)  # R_cam_from_world, rows X, Y, Z
    np.testing.assert_allclose(rows, t.rotation.T, atol=1e-12)
    # from base_link the height is 0.12 m less unless the base frame's height is given
    from_link = mount_from_transform(tf.lookup("base_link", "zed_left_camera_optical_frame", 0), base_height_m=0.12)
    assert from_link.height_m == pytest.approx(mount.height_m, abs=1e-15)


def test_a_ground_point_projects_the_same_through_tf_and_through_the_camera():
    """A real projection: a ground point seen through the TF chain (cv2.projectPoints with the optical frame's
    pose) lands on the pixel the simulator's camera model puts it, for the mount derived from that chain."""
    import cv2

    tf = _buffer([("base_link", "cam", _t((0.2, -0.1, 0.7), (-6.0, 20.0, -15.0))),
                  ("cam", "cam_optical", _t(quat=OPTICAL_Q))])
    t = tf.lookup("base_link", "cam_optical", 0)
    mount = mount_from_transform(t)
    k = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
    ground = np.array([[2.0, 0.3, 0.0], [3.5, -1.0, 0.0], [1.5, 0.0, 0.0]])
    inv = t.inverse()
    uv_tf = cv2.projectPoints(ground, cv2.Rodrigues(inv.rotation)[0], inv.translation, k, None)[0].reshape(-1, 2)
    rot = camera_axes(0.0, mount.pitch_deg, mount.roll_deg, mount.yaw_deg)
    centre = np.array([mount.x_m, mount.y_m, mount.height_m])
    cam = (ground - centre) @ rot.T
    uv_model = (cam[:, :2] / cam[:, 2:]) * 300.0 + [160.0, 120.0]
    np.testing.assert_allclose(uv_tf, uv_model, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_the_mount_round_trips_to_1e_9(seed):
    rng = np.random.default_rng(seed)
    for convention in ("optical", "body"):
        mount = Mount(pitch_deg=rng.uniform(-70, 70), roll_deg=rng.uniform(-40, 40), yaw_deg=rng.uniform(-85, 85),
                      height_m=rng.uniform(0.1, 2.0), x_m=rng.uniform(-1, 1), y_m=rng.uniform(-1, 1))
        t = transform_from_mount(mount, convention)
        again = mount_from_transform(t, convention)
        np.testing.assert_allclose(transform_from_mount(again, convention).rotation, t.rotation, atol=1e-9)
        np.testing.assert_allclose(list(vars(again).values()), list(vars(mount).values()), atol=1e-9)


def test_bad_conventions_and_quaternions_are_named():
    with pytest.raises(ValueError, match="convention"):
        mount_from_transform(Transform.identity(), "ned")
    with pytest.raises(ValueError, match="quaternion"):
        Transform.from_quaternion((0, 0, 0, 0), (0, 0, 0))


def _yaw(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def test_the_buffer_interpolates_and_refuses_to_extrapolate():
    tf = TransformBuffer(tolerance_s=0.01)
    tf.set_transform("odom", "base_link", 1_000_000_000, Transform(_yaw(0.0), np.array([0.0, 0.0, 0.0])), False)
    tf.set_transform("odom", "base_link", 2_000_000_000, Transform(_yaw(40.0), np.array([1.0, 2.0, 0.0])), False)
    mid = tf.lookup("odom", "base_link", 1_500_000_000)
    np.testing.assert_allclose(mid.translation, [0.5, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(mid.rotation, _yaw(20.0), atol=1e-12)
    with pytest.raises(TransformError, match="extrapolation"):
        tf.lookup("odom", "base_link", 2_100_000_000)
    with pytest.raises(TransformError, match="'map' is not in TF"):
        tf.lookup("map", "base_link", 1_500_000_000)
    tf.set_transform("world", "other", 0, Transform.identity(), True)
    with pytest.raises(TransformError, match="not connected"):
        tf.lookup("other", "base_link", 1_500_000_000)


def test_a_goal_given_earlier_in_the_robot_frame_travels_through_odom():
    """A goal 3 m ahead of base_link at t0; at t1 the robot has driven 1 m forward and turned 90 deg left: the goal
    is then 2 m ahead... of the old heading, i.e. 2 m to the robot's right."""
    tf = TransformBuffer()
    tf.set_transform("odom", "base_link", 0, Transform.identity(), False)
    tf.set_transform("odom", "base_link", 10, Transform(_yaw(90.0), np.array([1.0, 0.0, 0.0])), False)
    now_from_then = tf.lookup_full("base_link", 10, "base_link", 0, "odom")
    np.testing.assert_allclose(now_from_then.apply([3.0, 0.0, 0.0]), [0.0, -2.0, 0.0], atol=1e-12)
    assert now_from_then.inverse().planar() == pytest.approx((1.0, 0.0, math.pi / 2))
