"""UR5 (servoL thread), RealSense, SpaceMouse and Franka drivers, against fake SDKs."""

from __future__ import annotations

import importlib.util
import queue
import time
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autoserl.pose import quat_from_rotvec, rotation_distance
from real.fakes.rtde import FakeURRobot
from real.interfaces import ConnectionLost, DriverTimeout, MissingDriverPackage, NotConnected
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


class _FakeClock:
    """The camera's clock, moved by the test: frame ages never depend on the scheduler."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class _FakeFrames:
    """A frameset of one colour frame, which it is itself (``get_data``, truthy when present)."""

    def __init__(self, img):
        self.img = img

    def get_color_frame(self):
        return self

    def __bool__(self):
        return True

    def get_data(self):
        return self.img


class _FakeDevice:
    def __init__(self, serial):
        self.serial = serial

    def get_info(self, what):
        return self.serial


class _FakeStreamConfig:
    def enable_device(self, serial):
        self.serial = serial

    def enable_stream(self, *args):
        self.stream = args


class _FakePipeline:
    """Delivers a frame only when the test pushes one; on its timeout ``wait_for_frames``
    raises as the real SDK does ("Frame didn't arrive within ...")."""

    def __init__(self, pending: queue.Queue, started: dict):
        self.pending, self.started = pending, started

    def start(self, cfg):
        self.started["serial"] = cfg.serial
        self.started["stream"] = cfg.stream

    def wait_for_frames(self, timeout_ms):
        try:
            return _FakeFrames(self.pending.get(timeout=timeout_ms / 1000))
        except queue.Empty:
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}") from None

    def stop(self):
        pass


def _fake_rs(serials=("111", "222")):
    """A fake ``pyrealsense2``; ``rs.push(counter)`` makes the next frame, its blue channel
    (BGR) set to ``counter``, so a test decides which frames exist instead of racing a stream."""
    started: dict = {}
    pending: queue.Queue = queue.Queue()

    def push(counter: int) -> None:
        img = np.zeros((480, 640, 3), np.uint8)
        img[:, :, 0] = counter
        pending.put(img)

    rs = types.SimpleNamespace(
        camera_info=types.SimpleNamespace(serial_number="serial"),
        stream=types.SimpleNamespace(color="color"),
        format=types.SimpleNamespace(bgr8="bgr8"),
        context=lambda: types.SimpleNamespace(
            query_devices=lambda: [_FakeDevice(s) for s in serials]),
        config=_FakeStreamConfig,
        pipeline=lambda: _FakePipeline(pending, started),
        push=push)
    return rs, started


def _wait_for_frames(cam: RealSenseCamera, n: int) -> None:
    """Until the stream thread has taken in ``n`` frames, however long a busy machine delays it."""
    deadline = time.monotonic() + 10.0
    while cam.frames < n:
        assert time.monotonic() < deadline, f"the stream thread took in {cam.frames} of {n} frames"
        time.sleep(0.005)


def test_realsense_selects_by_serial_and_keeps_the_newest_frame():
    rs, started = _fake_rs()
    clock = _FakeClock()
    cam = RealSenseCamera(RealSenseConfig(serial="222", crop=(80, 0, 560, 480)), rs_module=rs,
                          clock=clock)
    rs.push(1)
    cam.connect()  # returns once the first frame is in
    try:
        assert started["serial"] == "222" and started["stream"][1:4] == (640, 480, "bgr8")
        a = cam.read()
        assert a.shape == (128, 128, 3) and a.dtype == np.uint8
        assert a[0, 0, 2] == 1 and a[0, 0, 0] == 0  # BGR → RGB put the counter in channel 2
        for counter in (2, 3, 4):
            rs.push(counter)
        _wait_for_frames(cam, 4)
        assert cam.read()[0, 0, 2] == 4  # the newest of the frames that arrived between reads
        assert cam.read()[0, 0, 2] == 4  # read() copies; it does not wait for a new frame
    finally:
        cam.disconnect()


def test_realsense_without_a_first_frame_fails_to_connect_and_stops_the_stream():
    rs, _ = _fake_rs()
    cam = RealSenseCamera(RealSenseConfig(serial="111", first_frame_timeout=0.3), rs_module=rs)
    with pytest.raises(ConnectionLost, match=r"no frame arrived within 0.3 s.*USB 3"):
        cam.connect()
    assert not cam.is_connected and not cam._thread.is_alive()
    with pytest.raises(NotConnected):
        cam.read()
    rs.push(5)  # the stream comes up: a second connect works
    cam.connect()
    try:
        assert cam.read()[0, 0, 2] == 5
    finally:
        cam.disconnect()


def test_realsense_unknown_serial_lists_the_connected_ones():
    rs, _ = _fake_rs()
    with pytest.raises(ConnectionLost, match=r"333.*\['111', '222'\]"):
        RealSenseCamera(RealSenseConfig(serial="333"), rs_module=rs).connect()


def test_realsense_stale_frame_is_a_timeout():
    rs, _ = _fake_rs()
    clock = _FakeClock()
    cam = RealSenseCamera(RealSenseConfig(serial="111", max_frame_age=0.05), rs_module=rs,
                          clock=clock)
    rs.push(7)
    cam.connect()
    try:
        clock.t += 0.04
        assert cam.read()[0, 0, 2] == 7  # 40 ms old: still fresh
        clock.t += 0.02  # the stream has died: no frame for 60 ms
        with pytest.raises(DriverTimeout, match="newest frame is 60 ms old"):
            cam.read()
    finally:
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
