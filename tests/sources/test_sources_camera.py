"""Live camera source: reading a video file, clean errors for missing devices, the operator."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.sources.camera import CameraCapture, CameraError, CameraSource, intrinsics_for


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    assert w.isOpened()
    for i in range(4):
        bgr = np.zeros((48, 64, 3), np.uint8)
        bgr[..., 2] = 50 * (i + 1)          # red ramps up frame by frame
        bgr[:, :16, 1] = 200                # a green band on the left
        w.write(bgr)
    w.release()
    return path


def test_reads_a_video_file_as_rgb(video):
    cam = CameraCapture(str(video))
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    cam.close()
    assert len(frames) == 4
    assert all(f.rgb.shape == (48, 64, 3) and f.rgb.dtype == np.uint8 and f.depth is None for f in frames)
    reds = [f.rgb[..., 0].mean() for f in frames]
    assert reds == sorted(reds) and reds[-1] > 150       # channel order is RGB
    assert frames[0].rgb[:, :16, 1].mean() > 150


def test_resize_and_loop(video):
    cam = CameraCapture(str(video), width=32, height=24, loop=True)
    shapes = [cam.read().rgb.shape for _ in range(7)]
    cam.close()
    assert shapes == [(24, 32, 3)] * 7


def test_clean_errors():
    with pytest.raises(CameraError, match="does not exist"):
        CameraCapture("no/such/clip.mp4")
    with pytest.raises(CameraError, match="no camera at index"):
        CameraCapture(97)
    with pytest.raises(ValueError):
        CameraCapture(0, width=320)


def test_depth_from_a_file_is_refused(video):
    with pytest.raises(CameraError, match="no depth stream"):
        CameraCapture(str(video), depth="on")


def test_operator_publishes_images_and_stops_at_the_end(video):
    h = Harness(CameraSource, {"device": str(video)})
    for i in range(6):
        h.feed("tick", Tick(count=i))
    imgs = h.outputs["image"]
    assert len(imgs) == 4 and imgs[0].image.array().shape == (48, 64, 3)
    assert not h.outputs["rgbd"]                  # a file has no depth
    assert h.ctx.stop_code == 0
    h.close()
    with pytest.raises(CameraError):
        Harness(CameraSource, {"device": 97})


def test_intrinsics_fill_from_fovy():
    k = intrinsics_for(320, 240, fovy_deg=60.0)
    assert k.fx == k.fy == pytest.approx(120 / np.tan(np.radians(30)))
    assert (k.cx, k.cy) == (159.5, 119.5)
    k = intrinsics_for(320, 240, fx=300.0, cx=160.0)
    assert (k.fx, k.fy, k.cx, k.cy) == (300.0, 300.0, 160.0, 119.5)
