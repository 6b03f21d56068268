"""UR5 (servoL thread), RealSense, SpaceMouse and Franka drivers, against fake SDKs."""

from __future__ import annotations

import importlib.util
import time
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoserl.pose import quat_from_rotvec, rotation_distance
from real.fakes.rtde import FakeURRobot
from real.interfaces import ConnectionLost, DriverTimeout, MissingDriverPackage
from real.realsense import RealSenseCamera, RealSenseConfig, crop_and_resize
from real.spacemouse import SpaceMouseConfig, SpaceMouseTeleop, map_axes
from real.ur5 import UR5Arm, UR5Config, pose_to_ur, ur_to_pose

# --- UR5 ----------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_rotation_vector_quaternion_boundary_round_trips(rotvec, xyz):
    pose = np.concatenate([xyz, quat_from_rotvec(np.asarray(rotvec))])
    back = ur_to_pose(pose_to_ur(pose))
    np.testing.assert_allclose(back[:3], pose[:3])
    assert rotation_distance(back, pose) < 1e-7


@pytest.fixture
def ur5():
    robot = FakeURRobot()
    arm = UR5Arm(UR5Config(ip="127.0.0.1", target_timeout=0.3), control_factory=robot.control,
                 receive_factory=robot.receive, dashboard_factory=robot.dashboard)
    arm.connect()
    yield arm, robot
    arm.disconnect()


def test_servo_thread_interpolates_toward_each_target_at_125hz(ur5):
    arm, robot = ur5
    start = arm.tcp_pose()
    target = start.copy()
    target[0] += 0.01  # 1 cm in one 10 Hz period: 0.1 m/s, under the 0.25 m/s cap
    arm.move_to(target)
    time.sleep(0.2)
    calls = [c for c in robot.servo_calls]
    assert 15 <= len(calls) <= 30  # ~125 Hz for 0.2 s
    xs = np.array([c[1][0] for c in calls])
    times = np.array([c[0] for c in calls])
    assert np.all(np.diff(xs) >= -1e-12)  # monotone, no jump
    # the ramp is in time (1 cm over the 0.1 s control period, 0.1 m/s), so a tick the
    # scheduler delays steps further: bound each step by the ramp over the time between the
    # two commands, plus one servo period for the gap between reading the clock and sending
    assert np.all(np.diff(xs) <= 0.1 * (np.diff(times) + 1 / 125))
    np.testing.assert_allclose(arm.tcp_pose()[:3], target[:3], atol=1e-6)
    dt, lookahead, gain = calls[0][2]
    assert dt == pytest.approx(1 / 125) and lookahead == 0.1 and gain == 300.0


def test_servo_speed_cap(ur5):
    arm, robot = ur5
    target = arm.tcp_pose()
    target[1] += 0.2  # far: the cap (0.25 m/s) limits every tick to 2 mm
    arm.move_to(target)
    time.sleep(0.1)
    ys = np.array([c[1][1] for c in robot.servo_calls])
    assert np.max(np.diff(ys)) <= 0.25 / 125 + 1e-9


def test_stop_servo_stops_within_a_tick_and_timeout_rests(ur5):
    arm, robot = ur5
    target = arm.tcp_pose()
    target[2] -= 0.05
    arm.move_to(target)
    time.sleep(0.05)
    t0 = time.monotonic()
    arm.stop()
    assert robot.servo_stops and robot.servo_stops[-1] - t0 < 0.05
    n = len(robot.servo_calls)
    time.sleep(0.05)
    assert len(robot.servo_calls) == n and not arm.servoing
    arm.move_to(target)  # resumes from the measured pose
    time.sleep(0.4)  # no new target for target_timeout → servoStop
    assert len(robot.servo_stops) == 2 and not arm.servoing


def test_servo_failure_surfaces_as_connection_lost(ur5):
    arm, robot = ur5
    robot.fail_servo = True
    arm.move_to(arm.tcp_pose())
    time.sleep(0.05)
    with pytest.raises(ConnectionLost, match="servo thread stopped"):
        arm.tcp_pose()


def test_recover_unlocks_a_protective_stop(ur5):
    arm, robot = ur5
    robot.protective_stop = True
    robot.program_running = False
    arm.recover_errors()
    assert robot.unlocks == 1 and robot.reuploads == 1


def test_wrench_in_tcp_frame():
    robot = FakeURRobot(tcp_pose=(0.4, 0.0, 0.3, np.pi, 0.0, 0.0))  # tool z points down
    robot.force = [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
    arm = UR5Arm(UR5Config(ip="127.0.0.1", wrench_frame="tcp"), control_factory=robot.control,
                 receive_factory=robot.receive, dashboard_factory=None)
    arm.connect()
    try:
        np.testing.assert_allclose(arm.tcp_wrench()[:3], [0, 0, -10.0], atol=1e-9)
    finally:
        arm.disconnect()


@pytest.mark.skipif(importlib.util.find_spec("rtde_control") is not None,
                    reason="ur-rtde is installed")
def test_missing_sdk_names_the_pip_package():
    with pytest.raises(MissingDriverPackage, match="ur-rtde"):
        UR5Arm(UR5Config(ip="192.0.2.1")).connect()


@pytest.mark.skipif(importlib.util.find_spec("franky") is not None,
                    reason="franky is installed")
def test_missing_franky_names_the_pip_package():
    from real.franka import FrankaArm, FrankaConfig

    with pytest.raises(MissingDriverPackage, match="franky-control"):
        FrankaArm(FrankaConfig(hostname="192.0.2.1")).connect()


# --- RealSense with a fake pyrealsense2 ----------------------------------------------------------


def _fake_rs(serials=("111", "222")):
    rs = types.SimpleNamespace()
    rs.camera_info = types.SimpleNamespace(serial_number="serial")
    rs.stream = types.SimpleNamespace(color="color")
    rs.format = types.SimpleNamespace(bgr8="bgr8")
    started = {}

    class Dev:
        def __init__(self, s):
            self.s = s

        def get_info(self, what):
            return self.s

    class Context:
        def query_devices(self):
            return [Dev(s) for s in serials]

    class Config:
        def enable_device(self, s):
            self.serial = s

        def enable_stream(self, *args):
            self.stream = args

    class Frame:
        def __init__(self, img):
            self.img = img

        def __bool__(self):
            return True

        def get_data(self):
            return self.img

    class Frames:
        def __init__(self, img):
            self.img = img

        def get_color_frame(self):
            return Frame(self.img)

    class Pipeline:
        def __init__(self):
            self.n = 0

        def start(self, cfg):
            started["serial"] = cfg.serial
            started["stream"] = cfg.stream

        def wait_for_frames(self, timeout_ms):
            time.sleep(0.005)
            self.n += 1
            img = np.zeros((480, 640, 3), np.uint8)
            img[:, :, 0] = self.n % 256  # blue channel counts frames (BGR)
            return Frames(img)

        def stop(self):
            pass

    rs.context, rs.config, rs.pipeline = Context, Config, Pipeline
    return rs, started


def test_realsense_selects_by_serial_and_keeps_the_newest_frame():
    rs, started = _fake_rs()
    cam = RealSenseCamera(RealSenseConfig(serial="222", crop=(80, 0, 560, 480)), rs_module=rs)
    cam.connect()
    try:
        assert started["serial"] == "222" and started["stream"][1:4] == (640, 480, "bgr8")
        time.sleep(0.1)
        a = cam.read()
        # the next frame, however long a loaded machine keeps the stream thread waiting
        deadline = time.monotonic() + 5.0
        b = cam.read()
        while b[0, 0, 2] == a[0, 0, 2] and time.monotonic() < deadline:
            time.sleep(0.01)
            b = cam.read()
        assert a.shape == (128, 128, 3) and a.dtype == np.uint8
        assert b[0, 0, 2] > a[0, 0, 2]  # newer frame; BGR → RGB put the counter in channel 2
    finally:
        cam.disconnect()


def test_realsense_unknown_serial_lists_the_connected_ones():
    rs, _ = _fake_rs()
    with pytest.raises(ConnectionLost, match=r"333.*\['111', '222'\]"):
        RealSenseCamera(RealSenseConfig(serial="333"), rs_module=rs).connect()


def test_realsense_stale_frame_is_a_timeout():
    rs, _ = _fake_rs()
    cam = RealSenseCamera(RealSenseConfig(serial="111", max_frame_age=0.05), rs_module=rs)
    cam.connect()
    time.sleep(0.05)
    cam._quit.set()  # the stream dies
    time.sleep(0.15)
    with pytest.raises(DriverTimeout, match="ms old"):
        cam.read()
    cam.disconnect()


def test_crop_and_resize():
    img = np.zeros((480, 640, 3), np.uint8)
    img[:, 320:] = 255
    out = crop_and_resize(img, (160, 0, 480, 480), (64, 64))
    assert out.shape == (64, 64, 3)
    assert out[:, :30].max() == 0 and out[:, 34:].min() == 255


# --- SpaceMouse with a fake device ---------------------------------------------------------------


def test_spacemouse_mapping_and_button_events():
    cfg = SpaceMouseConfig(axis_order=("y", "x", "z", "roll", "pitch", "yaw"),
                           axis_signs=(1, -1, 1, 1, 1, 1), deadzone=0.1, rotation_gain=0.5)
    a = map_axes({"x": 0.5, "y": 0.05, "z": -2.0, "roll": 0.4}, cfg)
    np.testing.assert_allclose(a, [0.0, -0.5, -1.0, 0.2, 0.0, 0.0])

    states = [types.SimpleNamespace(x=0.3, y=0, z=0, roll=0, pitch=0, yaw=0, buttons=[0, 0]),
              types.SimpleNamespace(x=0.3, y=0, z=0, roll=0, pitch=0, yaw=0, buttons=[1, 0]),
              types.SimpleNamespace(x=0.3, y=0, z=0, roll=0, pitch=0, yaw=0, buttons=[1, 0])]

    class Device:
        i = 0

        def read(self):
            s = states[min(self.i, len(states) - 1)]
            self.i += 1
            return s

        def close(self):
            pass

    teleop = SpaceMouseTeleop(SpaceMouseConfig(), open_fn=lambda c: Device())
    teleop.connect()
    try:
        assert teleop.wait_for_state()
        time.sleep(0.05)
        np.testing.assert_allclose(teleop.action(), [0.3, 0, 0, 0, 0, 0], atol=1e-6)
        assert teleop.poll() == "success" and teleop.poll() is None  # one press, one event
    finally:
        teleop.disconnect()
