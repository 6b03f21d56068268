"""Intel RealSense colour cameras through ``pyrealsense2``.

One pipeline per camera, chosen by serial number (never "the first camera found": two wrist
cameras would swap silently). A background thread waits for frames and keeps only the newest,
already converted BGR → RGB, cropped and resized to the observation size, so the control loop's
``read()`` is a copy that never waits on USB. A frame older than ``max_frame_age`` raises
:class:`~real.interfaces.DriverTimeout` (a dead stream must not feed the policy a frozen image).
``connect()`` returns once the first frame is in, so the first observation after it has an
image; a stream that delivers none within ``first_frame_timeout`` is a
:class:`~real.interfaces.ConnectionLost`.

``pyrealsense2`` is imported at connect (pip package ``pyrealsense2``; it also needs
``libusb-1.0``). Tests pass a fake module.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from real.interfaces import Camera, ConnectionLost, DriverTimeout, NotConnected, require_package

__all__ = ["RealSenseCamera", "RealSenseConfig", "crop_and_resize", "list_serials"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RealSenseConfig:
    """Args:
        serial: the camera's serial number (a string of digits; see :func:`list_serials`).
        width / height / fps: the colour stream requested from the camera.
        crop: ``(x0, y0, x1, y1)`` pixels of the stream kept before resizing, or ``None``.
        size: ``(height, width)`` of the observation image.
        max_frame_age: seconds after which the newest frame counts as stale.
        first_frame_timeout: seconds ``connect()`` waits for the first frame (a RealSense
            usually streams within about a second of starting).
    """

    serial: str
    width: int = 640
    height: int = 480
    fps: int = 30
    crop: tuple[int, int, int, int] | None = None
    size: tuple[int, int] = (128, 128)
    max_frame_age: float = 0.25
    first_frame_timeout: float = 5.0

    def __post_init__(self) -> None:
        if not isinstance(self.serial, str) or not self.serial.isdigit():
            raise ValueError(f"RealSense serial must be a string of digits (quote it in the "
                             f"config), got {self.serial!r}")
        if self.fps not in (6, 15, 30, 60, 90):
            raise ValueError(f"RealSense fps must be 6, 15, 30, 60 or 90, got {self.fps}")
        if self.crop is not None:
            x0, y0, x1, y1 = self.crop
            if not (0 <= x0 < x1 <= self.width and 0 <= y0 < y1 <= self.height):
                raise ValueError(f"RealSense crop {self.crop} must satisfy 0 <= x0 < x1 <= "
                                 f"{self.width} and 0 <= y0 < y1 <= {self.height}")
        h, w = self.size
        if not (8 <= h <= 1024 and 8 <= w <= 1024):
            raise ValueError(f"image size must be 8…1024 pixels a side, got {self.size}")
        if not self.max_frame_age > 0:
            raise ValueError(f"max_frame_age must be > 0 s, got {self.max_frame_age}")
        if not self.first_frame_timeout > 0:
            raise ValueError(f"first_frame_timeout must be > 0 s, got {self.first_frame_timeout}")


def crop_and_resize(image: np.ndarray, crop: tuple[int, int, int, int] | None,
                    size: tuple[int, int]) -> np.ndarray:
    """Crop ``(x0, y0, x1, y1)`` then resize to ``(height, width)`` (area averaging)."""
    import cv2

    if crop is not None:
        x0, y0, x1, y1 = crop
        image = image[y0:y1, x0:x1]
    h, w = size
    if image.shape[:2] != (h, w):
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image, dtype=np.uint8)


def list_serials(rs_module=None) -> list[str]:
    """Serial numbers of the RealSense devices plugged in."""
    rs = rs_module or require_package("pyrealsense2", "pyrealsense2")
    return [dev.get_info(rs.camera_info.serial_number) for dev in rs.context().query_devices()]


class RealSenseCamera(Camera):
    """See the module docstring."""

    name = "RealSense camera"

    def __init__(self, config: RealSenseConfig, rs_module=None,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config
        self.name = f"RealSense {config.serial}"
        self.size = config.size
        self._rs = rs_module
        self.clock = clock
        self._pipeline = None
        self._thread: threading.Thread | None = None
        self._quit = threading.Event()
        self._lock = threading.Lock()
        self._frame: np.ndarray | None = None
        self._frame_time = 0.0
        self._first_frame = threading.Event()
        self._error: BaseException | None = None
        self.frames = 0

    @property
    def is_connected(self) -> bool:
        return self._pipeline is not None

    def connect(self) -> None:
        if self._pipeline is not None:
            return
        rs = self._rs or require_package("pyrealsense2", "pyrealsense2")
        self._rs = rs
        found = list_serials(rs)
        if self.config.serial not in found:
            raise ConnectionLost(
                f"no RealSense camera with serial {self.config.serial} (connected: "
                f"{found or 'none'}); check the USB cable and the config's camera serials")
        import cv2  # noqa: F401  (now, rather than on the stream thread's first frame)

        c = self.config
        pipeline = rs.pipeline()
        cfg = rs.config()
        cfg.enable_device(c.serial)
        cfg.enable_stream(rs.stream.color, c.width, c.height, rs.format.bgr8, c.fps)
        try:
            pipeline.start(cfg)
        except Exception as exc:
            raise ConnectionLost(f"{self.name}: starting the colour stream "
                                 f"{c.width}x{c.height}@{c.fps} failed: {exc}") from exc
        self._pipeline = pipeline
        self._quit.clear()
        self._first_frame.clear()
        self._frame, self._error = None, None
        self._thread = threading.Thread(target=self._run, name=f"realsense-{c.serial}",
                                        daemon=True)
        self._thread.start()
        if not self._first_frame.wait(c.first_frame_timeout):
            error = self._error
            self.disconnect()
            raise ConnectionLost(
                f"{self.name}: the colour stream started but no frame arrived within "
                f"{c.first_frame_timeout:g} s (last error: {error!r}); check that the camera is "
                f"on a USB 3 port and that no other program holds it")

    def _run(self) -> None:
        while not self._quit.is_set():
            try:
                frames = self._pipeline.wait_for_frames(1000)
                color = frames.get_color_frame()
                if not color:
                    continue
                bgr = np.asanyarray(color.get_data())
                rgb = crop_and_resize(bgr[:, :, ::-1], self.config.crop, self.config.size)
            except Exception as exc:  # a missed frame; read() reports staleness
                self._error = exc
                if self._quit.is_set():
                    return
                continue
            with self._lock:
                self._frame = rgb
                self._frame_time = self.clock()
                self.frames += 1
            self._first_frame.set()

    def read(self) -> np.ndarray:
        if self._pipeline is None:
            raise NotConnected(f"{self.name} is not connected")
        with self._lock:
            frame, t = self._frame, self._frame_time
        age = self.clock() - t
        if frame is None or age > self.config.max_frame_age:
            why = "no frame yet" if frame is None else f"newest frame is {age * 1000:.0f} ms old"
            raise DriverTimeout(f"{self.name}: {why} (last error: {self._error!r})")
        return frame.copy()

    def disconnect(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            except Exception as exc:
                log.warning("%s: stopping the pipeline failed: %r", self.name, exc)
        self._pipeline = None
