"""RGB-D datasets on disk: a folder described by ``dataset.yaml``, or the TUM RGB-D layout.

``dataset.yaml`` (all keys required, no others)::

    intrinsics: {fx: 481.2, fy: -480.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
    depth_scale: 5000.0            # metres = raw / depth_scale; raw 0 = no depth
    color: color/{i}.png           # str.format pattern, {i} is the frame id (format specs work: {i:05d})
    depth: depth/{i}.png
    frames: [1, 2, 3, 4, 5]
    poses: {file: pose.txt, format: tx ty tz qx qy qz qw, convention: camera_to_world}

The pose file has one whitespace-separated line per frame, in the order of ``frames``
(``#`` comments and blank lines skipped). ``format`` names the columns; it must contain
``tx ty tz qx qy qz qw`` and may contain ``i`` (the frame id: then lines are matched by id and
the file may hold more frames than ``frames`` lists) or ``timestamp``/``-`` (ignored).
``convention`` is ``camera_to_world`` (T_wc) or ``world_to_camera`` (T_cw, inverted on load).

TUM RGB-D layout (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``): each colour image is paired
with the nearest depth image and the nearest ground-truth pose by timestamp (within
``max_dt`` seconds, TUM's own association rule); depth scale 5000. TUM files carry no
intrinsics: they are the published calibration of the Freiburg camera named in the folder
(``freiburg1/2/3``), else the ROS default (525, 525, 319.5, 239.5), unless given explicitly.

Negative focal lengths (ICL-NUIM has fy < 0: image v grows against the camera y axis) are
converted to the OpenCV convention so that everything downstream sees a standard pinhole
camera. With S = diag(sign fx, sign fy, 1) (so that S·p_cam is an OpenCV camera point):
if det S = +1 the camera is turned (T_wc ← T_wc·S); if det S = −1 a rotation cannot absorb
the flip, so the world is mirrored along the same axis as well (T_wc ← S·T_wc·S). Both keep
T_wc a proper rigid transform and reproduce the same pixels; geometry is consistent across
frames (only its handedness relative to the original dataset frame changes).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

import yaml

from operators.common.camera import PinholeCamera, opencv_convention
from operators.common.geometry import quat_to_matrix
from operators.common.images import resize_nearest_centred

YAML_KEYS = {"intrinsics", "depth_scale", "color", "depth", "frames", "poses"}
INTRINSIC_KEYS = {"fx", "fy", "cx", "cy", "width", "height"}
POSE_KEYS = {"file", "format", "convention"}
POSE_COLUMNS = ("tx", "ty", "tz", "qx", "qy", "qz", "qw")
CONVENTIONS = ("camera_to_world", "world_to_camera")

# published TUM RGB-D calibrations (fx, fy, cx, cy) by camera
TUM_INTRINSICS = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
}
ROS_DEFAULT_INTRINSICS = (525.0, 525.0, 319.5, 239.5)


class DatasetError(ValueError):
    """A dataset folder or file that cannot be read as described."""


@dataclass
class Frame:
    """One RGB-D frame: ``rgb`` H×W×3 uint8, ``depth`` H×W float32 metres (0 = none), ``T_wc`` 4×4."""

    id: Any
    rgb: np.ndarray
    depth: np.ndarray
    T_wc: np.ndarray
    intrinsics: PinholeCamera
    timestamp: float | None = None


# ------------------------------------------------------------------------------------ rotations

def pose_matrix(t: Sequence[float], q: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    try:
        T[:3, :3] = quat_to_matrix(q)
    except ValueError as e:  # a zero quaternion in a poses file
        raise DatasetError(str(e)) from None
    T[:3, 3] = [float(c) for c in t]
    return T


def normalize_focal(intr: PinholeCamera, T_wc: np.ndarray) -> tuple[PinholeCamera, np.ndarray]:
    """OpenCV-convention intrinsics (positive focals) and the matching camera-to-world pose."""
    try:
        return opencv_convention(intr, T_wc)
    except ValueError as e:
        raise DatasetError(str(e)) from None


# ------------------------------------------------------------------------------------ readers

def _read_color(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"cannot read colour image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _read_depth(path: Path, depth_scale: float) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise DatasetError(f"cannot read depth image {path}")
    if raw.ndim != 2:
        raise DatasetError(f"depth image {path} has {raw.shape[2]} channels, expected one")
    return raw.astype(np.float32) / np.float32(depth_scale)


def _table(path: Path) -> list[list[str]]:
    if not path.is_file():
        raise DatasetError(f"missing file {path}")
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            rows.append(line.split())
    return rows


def _nearest(times: np.ndarray, t: float) -> int:
    j = int(np.searchsorted(times, t))
    cands = [c for c in (j - 1, j) if 0 <= c < len(times)]
    return min(cands, key=lambda c: abs(times[c] - t))


class RGBDDataset:
    """Random access to the frames of a dataset folder (``dataset.yaml`` or TUM layout).

    ``scale`` > 1 downscales every frame (colour by area averaging, depth by nearest sample so
    no depth is invented across edges) and the intrinsics with it."""

    def __init__(self, path: str | Path, *, scale: float = 1.0, intrinsics: PinholeCamera | None = None,
                 max_dt: float = 0.02) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise DatasetError(f"dataset folder {self.path} does not exist")
        if scale <= 0:
            raise DatasetError(f"scale must be positive, got {scale}")
        self.scale = float(scale)
        if (self.path / "dataset.yaml").is_file():
            self.layout = "yaml"
            self._load_yaml(intrinsics)
        elif (self.path / "rgb.txt").is_file():
            self.layout = "tum"
            self._load_tum(intrinsics, max_dt)
        else:
            raise DatasetError(f"{self.path} has neither dataset.yaml nor rgb.txt (TUM layout)")
        if not self._entries:
            raise DatasetError(f"dataset {self.path} has no frames")
        intr0, _ = normalize_focal(self.raw_intrinsics, np.eye(4))
        w = max(1, int(round(intr0.width / self.scale)))
        h = max(1, int(round(intr0.height / self.scale)))
        self.intrinsics = intr0 if (w, h) == (intr0.width, intr0.height) else intr0.scaled(w, h)

    # -- yaml layout
    def _load_yaml(self, intrinsics: PinholeCamera | None) -> None:
        where = self.path / "dataset.yaml"
        try:
            spec = yaml.safe_load(where.read_text())
        except yaml.YAMLError as e:
            raise DatasetError(f"{where}: invalid YAML: {e}") from None
        if not isinstance(spec, dict):
            raise DatasetError(f"{where}: expected a mapping at top level")
        _exact_keys(spec, YAML_KEYS, str(where))
        _exact_keys(spec["intrinsics"], INTRINSIC_KEYS, f"{where}: intrinsics")
        _exact_keys(spec["poses"], POSE_KEYS, f"{where}: poses")
        ii = spec["intrinsics"]
        self.raw_intrinsics = intrinsics or PinholeCamera(float(ii["fx"]), float(ii["fy"]), float(ii["cx"]),
                                                             float(ii["cy"]), int(ii["width"]), int(ii["height"]))
        self.depth_scale = float(spec["depth_scale"])
        if self.depth_scale <= 0:
            raise DatasetError(f"{where}: depth_scale must be positive")
        frames = spec["frames"]
        if not isinstance(frames, list) or not frames:
            raise DatasetError(f"{where}: frames must be a non-empty list")
        for key in ("color", "depth"):
            if not isinstance(spec[key], str) or "{i" not in spec[key]:
                raise DatasetError(f"{where}: {key} must be a path pattern containing {{i}}")
        poses = self._read_pose_file(spec["poses"], frames, where)
        self._entries = [(f, self.path / spec["color"].format(i=f), self.path / spec["depth"].format(i=f), T, None)
                         for f, T in zip(frames, poses)]

    def _read_pose_file(self, ps: dict, frames: list, where: Path) -> list[np.ndarray]:
        cols = str(ps["format"]).split()
        missing = [c for c in POSE_COLUMNS if c not in cols]
        if missing:
            raise DatasetError(f"{where}: poses.format lacks {' '.join(missing)} (got {ps['format']!r})")
        if ps["convention"] not in CONVENTIONS:
            raise DatasetError(f"{where}: poses.convention must be one of {', '.join(CONVENTIONS)}, got {ps['convention']!r}")
        rows = _table(self.path / ps["file"])
        for n, r in enumerate(rows):
            if len(r) != len(cols):
                raise DatasetError(f"{self.path / ps['file']}: line {n + 1} has {len(r)} columns, format has {len(cols)}")
        at = {c: cols.index(c) for c in cols}

        def T_of(r: list[str]) -> np.ndarray:
            T = pose_matrix([r[at[c]] for c in POSE_COLUMNS[:3]], [r[at[c]] for c in POSE_COLUMNS[3:]])
            return T if ps["convention"] == "camera_to_world" else np.linalg.inv(T)

        if "i" in at:
            by_id = {r[at["i"]]: r for r in rows}
            try:
                return [T_of(by_id[str(f)]) for f in frames]
            except KeyError as e:
                raise DatasetError(f"{self.path / ps['file']}: no pose for frame {e.args[0]}") from None
        if len(rows) != len(frames):
            raise DatasetError(f"{self.path / ps['file']}: {len(rows)} poses for {len(frames)} frames "
                               "(add an 'i' column to the format to match poses by frame id)")
        return [T_of(r) for r in rows]

    # -- TUM layout
    def _load_tum(self, intrinsics: PinholeCamera | None, max_dt: float) -> None:
        self.depth_scale = 5000.0
        rgb = _table(self.path / "rgb.txt")
        dep = _table(self.path / "depth.txt")
        gt = _table(self.path / "groundtruth.txt")
        if not dep or not gt:
            raise DatasetError(f"{self.path}: depth.txt and groundtruth.txt must not be empty")
        dt = np.array([float(r[0]) for r in dep])
        gtt = np.array([float(r[0]) for r in gt])
        if np.any(np.diff(dt) < 0) or np.any(np.diff(gtt) < 0):
            raise DatasetError(f"{self.path}: timestamps in depth.txt / groundtruth.txt must be sorted")
        self._entries = []
        for r in rgb:
            t = float(r[0])
            j, g = _nearest(dt, t), _nearest(gtt, t)
            if abs(dt[j] - t) > max_dt or abs(gtt[g] - t) > max_dt:
                continue
            row = gt[g]
            if len(row) < 8:
                raise DatasetError(f"{self.path / 'groundtruth.txt'}: expected 'timestamp tx ty tz qx qy qz qw'")
            T = pose_matrix(row[1:4], row[4:8])
            self._entries.append((len(self._entries), self.path / r[1], self.path / dep[j][1], T, t))
        if intrinsics is not None:
            self.raw_intrinsics = intrinsics
        else:
            first = _read_color(self._entries[0][1]) if self._entries else np.zeros((480, 640, 3))
            name = str(self.path.resolve()).lower()
            fx, fy, cx, cy = next((v for k, v in TUM_INTRINSICS.items() if k in name), ROS_DEFAULT_INTRINSICS)
            self.raw_intrinsics = PinholeCamera(fx, fy, cx, cy, first.shape[1], first.shape[0])

    # -- access
    def __len__(self) -> int:
        return len(self._entries)

    @property
    def ids(self) -> list:
        return [e[0] for e in self._entries]

    def index_of(self, frame_id: Any) -> int:
        """Position of a frame id (as listed in ``frames``; compared as strings)."""
        for n, e in enumerate(self._entries):
            if str(e[0]) == str(frame_id):
                return n
        raise KeyError(f"no frame {frame_id!r} in {self.path} (frames: {self.ids[:10]}...)")

    def __getitem__(self, n: int) -> Frame:
        if not -len(self) <= n < len(self):
            raise IndexError(f"frame index {n} out of range 0..{len(self) - 1}")
        fid, cpath, dpath, T, stamp = self._entries[n]
        rgb = _read_color(cpath)
        depth = _read_depth(dpath, self.depth_scale)
        raw = self.raw_intrinsics
        if rgb.shape[:2] != (raw.height, raw.width) or depth.shape != (raw.height, raw.width):
            raise DatasetError(f"frame {fid}: images are {rgb.shape[1]}x{rgb.shape[0]} / {depth.shape[1]}x{depth.shape[0]}, "
                               f"intrinsics say {raw.width}x{raw.height}")
        _, T = normalize_focal(raw, T)
        w, h = self.intrinsics.width, self.intrinsics.height
        if (w, h) != (raw.width, raw.height):
            rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
            depth = resize_nearest_centred(depth, w, h)
        return Frame(fid, rgb, depth, T, self.intrinsics, stamp)


def _exact_keys(d: Any, keys: set[str], where: str) -> None:
    if not isinstance(d, dict):
        raise DatasetError(f"{where}: expected a mapping")
    extra, missing = set(d) - keys, keys - set(d)
    if extra or missing:
        parts = ([f"unknown key(s) {', '.join(sorted(extra))}"] if extra else []) + \
                ([f"missing key(s) {', '.join(sorted(missing))}"] if missing else [])
        raise DatasetError(f"{where}: {'; '.join(parts)}")
