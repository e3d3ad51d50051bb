"""``DatasetSource``: publishes the frames of an RGB-D dataset folder, one per ``tick``.

Params: ``path`` (a ``dataset.yaml`` folder or a TUM RGB-D sequence), ``loop`` (start again
after the last frame), ``scale`` (downscale factor), ``start`` (first frame index),
``stop_at_end`` (ask the runtime to stop this node once the frames are exhausted). The rate is
that of the graph timer wired to ``tick``. Poses are camera-to-world in the OpenCV camera
convention (see :mod:`operators.sources.dataset` for negative-focal datasets).
"""
from __future__ import annotations

import msgspec

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator
from operators.common.geometry import matrix_to_quat
from operators.msgs import RGBD, Pose

from .dataset import RGBDDataset


class DatasetSourceParams(msgspec.Struct, forbid_unknown_fields=True):
    path: str
    loop: bool = False
    scale: float = 1.0
    start: int = 0
    stop_at_end: bool = False
    frame_id: str = "camera"


class DatasetSource(Operator):
    Params = DatasetSourceParams
    inputs = {"tick": Tick}
    outputs = {"rgbd": RGBD}

    def setup(self) -> None:
        self.ds = RGBDDataset(self.params.path, scale=self.params.scale)
        if not 0 <= self.params.start < len(self.ds):
            raise ValueError(f"dataset source: start {self.params.start} outside 0..{len(self.ds) - 1}")
        self.next = self.params.start
        self.done = False
        i = self.ds.intrinsics
        self.intr = i.msg()
        self.log.info("dataset source: %s (%s layout, %d frames, %dx%d)", self.params.path, self.ds.layout,
                      len(self.ds), i.width, i.height)

    def on_input(self, name: str, msg) -> None:
        if name != "tick" or self.done:
            return
        if self.next >= len(self.ds):
            if not self.params.loop:
                self.done = True
                self.log.info("dataset source: all %d frames sent", len(self.ds))
                if self.params.stop_at_end:
                    self.ctx.request_stop(0)
                return
            self.next = 0
        f = self.ds[self.next]
        self.next += 1
        pose = Pose(t=[float(c) for c in f.T_wc[:3, 3]], q=[float(c) for c in matrix_to_quat(f.T_wc[:3, :3])])
        self.send("rgbd", RGBD(header=self.ctx.header(self.params.frame_id), rgb=NDArray.of(f.rgb),
                               depth=NDArray.of(f.depth.astype("float32")), intrinsics=self.intr, pose=pose))
