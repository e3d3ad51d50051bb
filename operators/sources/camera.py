"""Live camera source: OpenCV capture from a device index or a video file, RGB or RGB-D.

``CameraCapture`` is the plain reader; ``CameraSource`` is the operator around it, which reads
one frame per ``tick`` and publishes ``image`` (always) and ``rgbd`` (only when the device
gives depth: an OpenNI2 depth camera, if OpenCV was built with OpenNI2). A live camera knows
no pose: RGB-D frames carry the identity (camera frame = world) for a downstream odometry to
replace. Intrinsics are given, or derived from a vertical field of view.

A missing device, an unreadable file, or depth asked of a device without a depth stream is a
:class:`CameraError` with the reason, raised at setup rather than as empty frames later.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import msgspec
import numpy as np

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator
from operators.common.camera import PinholeCamera
from operators.msgs import RGBD, Image, Intrinsics, Pose


class CameraError(RuntimeError):
    """The camera or video cannot deliver what was asked."""


@dataclass(frozen=True)
class CameraFrame:
    rgb: np.ndarray               # H×W×3 uint8, RGB order
    depth: np.ndarray | None      # H×W float32 metres (0 = none), only from depth devices


def _as_index(device: int | str) -> int | None:
    if isinstance(device, int):
        return device
    s = str(device).strip()
    return int(s) if s.isdigit() else None


class CameraCapture:
    """Reads frames from a camera index or a video file with OpenCV.

    ``depth``: "off" (RGB only), "on" (an OpenNI2 depth stream is required), "auto" (use one
    if the device has it). ``width``/``height`` of 0 keep the device's size; otherwise frames
    are requested at that size and resized if the device ignores the request.
    """

    def __init__(self, device: int | str = 0, width: int = 0, height: int = 0, fps: float = 0.0,
                 depth: str = "off", loop: bool = False) -> None:
        if depth not in ("off", "on", "auto"):
            raise ValueError(f"depth must be 'off', 'on' or 'auto', got {depth!r}")
        if width < 0 or height < 0 or (width == 0) != (height == 0):
            raise ValueError(f"give both width and height (or neither), got {width}x{height}")
        self.device, self.width, self.height, self.loop = device, int(width), int(height), bool(loop)
        self.has_depth = False
        self.frames_read = 0
        index = _as_index(device)
        self.is_file = index is None
        cap = None
        if self.is_file:
            path = os.fspath(device)
            if not os.path.isfile(path):
                raise CameraError(f"video file {path!r} does not exist")
            if depth == "on":
                raise CameraError(f"depth requested, but a video file ({path}) has no depth stream")
            cap = cv2.VideoCapture(path)
            if not cap.isOpened():
                raise CameraError(f"cannot decode video file {path!r} (codec not supported by this OpenCV build?)")
        else:
            if depth in ("on", "auto"):
                cap = self._open_openni(index)
                if cap is None and depth == "on":
                    raise CameraError(f"camera {index} has no depth stream OpenCV can read "
                                      "(needs an OpenNI2 device and an OpenCV built with OpenNI2)")
                self.has_depth = cap is not None
            if cap is None:
                if not os.path.exists(f"/dev/video{index}") and os.name == "posix" and os.path.isdir("/dev"):
                    raise CameraError(f"no camera at index {index} (/dev/video{index} does not exist)")
                cap = cv2.VideoCapture(index)
                if not cap.isOpened():
                    raise CameraError(f"cannot open camera {index} (busy, or no permission on /dev/video{index}?)")
            if self.width and not self.has_depth:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
            if fps > 0:
                cap.set(cv2.CAP_PROP_FPS, fps)
        self._cap = cap

    @staticmethod
    def _open_openni(index: int):
        try:
            cap = cv2.VideoCapture(index, cv2.CAP_OPENNI2)
        except cv2.error:
            return None
        if not cap.isOpened():
            cap.release()
            return None
        return cap

    def read(self) -> CameraFrame | None:
        """The next frame, or None at the end of a (non-looping) video file."""
        if self._cap is None:
            raise CameraError("camera is closed")
        depth = None
        if self.has_depth:
            if not self._cap.grab():
                raise CameraError(f"depth camera {self.device} stopped delivering frames")
            ok_d, raw = self._cap.retrieve(flag=cv2.CAP_OPENNI_DEPTH_MAP)
            ok_c, bgr = self._cap.retrieve(flag=cv2.CAP_OPENNI_BGR_IMAGE)
            if not (ok_d and ok_c):
                raise CameraError(f"depth camera {self.device} returned an incomplete frame")
            depth = raw.astype(np.float32) * 1e-3   # OpenNI depth maps are millimetres
        else:
            ok, bgr = self._cap.read()
            if not ok:
                if self.is_file and self.loop and self.frames_read > 0:
                    self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    ok, bgr = self._cap.read()
                if not ok:
                    if self.is_file:
                        return None
                    raise CameraError(f"camera {self.device} stopped delivering frames")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        if self.width and (rgb.shape[1], rgb.shape[0]) != (self.width, self.height):
            rgb = cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA)
            if depth is not None:
                depth = cv2.resize(depth, (self.width, self.height), interpolation=cv2.INTER_NEAREST)
        self.frames_read += 1
        return CameraFrame(np.ascontiguousarray(rgb), depth)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def intrinsics_for(width: int, height: int, fx: float = 0.0, fy: float = 0.0, cx: float = -1.0,
                   cy: float = -1.0, fovy_deg: float = 60.0) -> Intrinsics:
    """Given intrinsics, with the unset ones (0 / -1) filled from a vertical field of view."""
    d = PinholeCamera.from_fovy(width, height, fovy_deg)
    return Intrinsics(fx=fx or d.fx, fy=fy or fx or d.fy, cx=cx if cx >= 0 else d.cx,
                      cy=cy if cy >= 0 else d.cy, width=width, height=height)


class CameraSource(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        device: int | str = 0         # camera index, or a video file path
        width: int = 0                # 0: the device's size
        height: int = 0
        fps: float = 0.0              # requested from the device (0: its default)
        depth: str = "off"            # off | on | auto
        loop: bool = False            # video files: start over at the end
        stop_at_end: bool = True      # video files: stop the node when the file ends
        fovy: float = 60.0            # used for any intrinsic left unset
        fx: float = 0.0
        fy: float = 0.0
        cx: float = -1.0
        cy: float = -1.0

    inputs = {"tick": Tick}
    outputs = {"image": Image, "rgbd": RGBD}

    def setup(self) -> None:
        p = self.params
        self.cam = CameraCapture(p.device, p.width, p.height, p.fps, p.depth, p.loop)
        self._intr: Intrinsics | None = None
        self._ended = False
        self.log.info("camera %r open (%s)", p.device, "RGB-D" if self.cam.has_depth else "RGB")

    def on_input(self, name: str, msg) -> None:
        if name != "tick" or self._ended:
            return
        frame = self.cam.read()
        if frame is None:
            self._ended = True
            self.log.info("video %r ended after %d frames", self.params.device, self.cam.frames_read)
            if self.params.stop_at_end:
                self.ctx.request_stop(0)
            return
        header = self.ctx.header("camera")
        self.send("image", Image(header=header, image=NDArray.of(frame.rgb)))
        if frame.depth is not None:
            if self._intr is None:
                p = self.params
                h, w = frame.rgb.shape[:2]
                self._intr = intrinsics_for(w, h, p.fx, p.fy, p.cx, p.cy, p.fovy)
            self.send("rgbd", RGBD(header=header, rgb=NDArray.of(frame.rgb), depth=NDArray.of(frame.depth),
                                   intrinsics=self._intr, pose=Pose()))

    def teardown(self) -> None:
        cam = getattr(self, "cam", None)
        if cam is not None:
            cam.close()
