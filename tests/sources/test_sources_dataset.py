"""RGB-D dataset source: dataset.yaml and TUM layouts, ICL negative focal, the operator."""
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.common.data import shared_data
from operators.common.geometry import matrix_to_quat, quat_to_matrix
from operators.sources.dataset import DatasetError, RGBDDataset
from operators.sources.dataset_operator import DatasetSource

ICL = shared_data("icl-livingroom-5")   # $ATLAS_FLOW_DATA or ../shared/data beside the checkout
pytestmark = pytest.mark.skipif(not ICL.is_dir(), reason="shared ICL data not present")


def test_reproduces_the_icl_frames():
    ds = RGBDDataset(ICL)
    assert len(ds) == 5 and ds.layout == "yaml" and ds.ids == [1, 2, 3, 4, 5]
    i = ds.intrinsics
    assert (i.fx, i.fy, i.cx, i.cy, i.width, i.height) == (481.2, 480.0, 319.5, 239.5, 640, 480)
    f = ds[0]
    raw_rgb = cv2.cvtColor(cv2.imread(str(ICL / "color/1.png")), cv2.COLOR_BGR2RGB)
    raw_d = cv2.imread(str(ICL / "depth/1.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(f.rgb, raw_rgb)
    assert f.depth.dtype == np.float32 and np.allclose(f.depth, raw_d / 5000.0)
    R = f.T_wc[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
    # pose line 1, y-mirrored (fy < 0 in the file): S T S with S = diag(1, -1, 1)
    line = [float(v) for v in (ICL / "pose.txt").read_text().split("\n")[0].split()]
    S = np.diag([1.0, -1.0, 1.0])
    assert np.allclose(f.T_wc[:3, :3], S @ quat_to_matrix(line[3:]) @ S)
    assert np.allclose(f.T_wc[:3, 3], S @ np.array(line[:3]))


@pytest.mark.parametrize("a,b", [(0, 1), (3, 4)])
def test_overlapping_frames_agree(a, b):
    ds = RGBDDataset(ICL)
    fa, fb = ds[a], ds[b]
    pa = fa.intrinsics.backproject(fa.depth, fa.T_wc, stride=1)
    pb = fb.intrinsics.backproject(fb.depth, fb.T_wc, stride=4)
    d, _ = cKDTree(pa).query(pb, distance_upper_bound=0.2)
    ov = d < 0.1
    assert ov.mean() > 0.2
    assert np.median(d[ov]) < 0.05


def test_scale_downsamples_images_and_intrinsics():
    ds = RGBDDataset(ICL, scale=4)
    f = ds[4]
    assert f.rgb.shape == (120, 160, 3) and f.depth.shape == (120, 160)
    assert ds.intrinsics.fx == pytest.approx(481.2 / 4) and ds.intrinsics.cx == pytest.approx(79.5)
    full = RGBDDataset(ICL)[4]
    assert np.isin(f.depth, full.depth).all()          # depth samples, never blends


def write_yaml(d: Path, **over) -> None:
    spec = {"intrinsics": "{fx: 481.2, fy: -480.0, cx: 319.5, cy: 239.5, width: 640, height: 480}",
            "depth_scale": "5000.0", "color": "color/{i}.png", "depth": "depth/{i}.png", "frames": "[1, 2]",
            "poses": "{file: pose.txt, format: tx ty tz qx qy qz qw, convention: camera_to_world}"} | over
    d.mkdir(parents=True, exist_ok=True)
    (d / "dataset.yaml").write_text("".join(f"{k}: {v}\n" for k, v in spec.items() if v is not None))


def test_yaml_validation(tmp_path):
    write_yaml(tmp_path / "a", extra="1")
    with pytest.raises(DatasetError, match="unknown key"):
        RGBDDataset(tmp_path / "a")
    write_yaml(tmp_path / "b", depth_scale=None)
    with pytest.raises(DatasetError, match="missing key.*depth_scale"):
        RGBDDataset(tmp_path / "b")
    write_yaml(tmp_path / "c")
    (tmp_path / "c" / "pose.txt").write_text("0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match="1 poses for 2 frames"):
        RGBDDataset(tmp_path / "c")
    with pytest.raises(DatasetError, match="neither dataset.yaml nor rgb.txt"):
        RGBDDataset(tmp_path)


def test_pose_file_by_frame_id_and_inverse_convention(tmp_path):
    d = tmp_path / "ds"
    shutil.copytree(ICL / "color", d / "color")
    shutil.copytree(ICL / "depth", d / "depth")
    lines = (ICL / "pose.txt").read_text().split("\n")[:5]
    rows = []
    for n, line in enumerate(lines, 1):
        v = [float(x) for x in line.split()]
        T = np.eye(4)
        T[:3, :3] = quat_to_matrix(v[3:])
        T[:3, 3] = v[:3]
        Ti = np.linalg.inv(T)
        rows.append(f"{n} " + " ".join(repr(float(x)) for x in list(Ti[:3, 3]) + list(matrix_to_quat(Ti[:3, :3]))))
    (d / "pose.txt").write_text("\n".join(reversed(rows)) + "\n")
    write_yaml(d, frames="[2, 4]", poses="{file: pose.txt, format: i tx ty tz qx qy qz qw, convention: world_to_camera}")
    ds = RGBDDataset(d)
    ref = RGBDDataset(ICL)
    assert np.allclose(ds[0].T_wc, ref[1].T_wc, atol=1e-9) and np.allclose(ds[1].T_wc, ref[3].T_wc, atol=1e-9)


def test_tum_layout_with_nearest_timestamp_association(tmp_path):
    d = tmp_path / "rgbd_dataset_freiburg1_test"
    (d / "rgb").mkdir(parents=True)
    (d / "depth").mkdir()
    ref = RGBDDataset(ICL)
    rgb_lines, depth_lines, gt_lines = ["# color images"], ["# depth maps"], ["# ground truth"]
    for n in range(3):
        t = 100.0 + n
        shutil.copy(ICL / f"color/{n + 1}.png", d / f"rgb/{t:.6f}.png")
        shutil.copy(ICL / f"depth/{n + 1}.png", d / f"depth/{t + 0.011:.6f}.png")
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth_lines.append(f"{t + 0.011:.6f} depth/{t + 0.011:.6f}.png")
        for dt in (-0.004, 0.003, 0.02):                 # 3 poses around each frame; nearest is +0.003
            T = ref[n].T_wc
            q = matrix_to_quat(T[:3, :3])
            shift = 0.0 if dt == 0.003 else 1.0
            gt_lines.append(f"{t + dt:.6f} {T[0, 3] + shift} {T[1, 3]} {T[2, 3]} {q[0]} {q[1]} {q[2]} {q[3]}")
    rgb_lines.append("200.000000 rgb/none.png")          # no depth near it: dropped
    (d / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (d / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (d / "groundtruth.txt").write_text("\n".join(sorted(gt_lines[1:], key=lambda s: float(s.split()[0]))) + "\n")
    ds = RGBDDataset(d)
    assert ds.layout == "tum" and len(ds) == 3
    assert ds.intrinsics.fx == 517.3                     # freiburg1 calibration from the folder name
    f = ds[1]
    assert f.timestamp == pytest.approx(101.0)
    assert np.array_equal(f.depth, ref[1].depth)
    assert np.allclose(f.T_wc[:3, 3], ref[1].T_wc[:3, 3], atol=1e-6)


def test_operator_publishes_frames_then_loops_or_stops():
    h = Harness(DatasetSource, {"path": str(ICL), "scale": 4})
    for n in range(6):
        h.set_time((n + 1) * 10**9)
        h.feed("tick", Tick(count=n))
    out = h.take("rgbd")
    assert len(out) == 5 and h.ctx.stop_code is None
    m = out[4]
    assert m.header.stamp == 5 * 10**9 and m.rgb.shape == [120, 160, 3] and m.depth.array().dtype == np.float32
    assert m.intrinsics.fy > 0 and m.intrinsics.width == 160
    ref = RGBDDataset(ICL, scale=4)[4]
    assert np.allclose(quat_to_matrix(m.pose.q), ref.T_wc[:3, :3], atol=1e-9) and np.allclose(m.pose.t, ref.T_wc[:3, 3])
    h2 = Harness(DatasetSource, {"path": str(ICL), "scale": 8, "loop": True, "start": 3})
    for n in range(4):
        h2.feed("tick", Tick(count=n))
    firsts = [np.array(x.depth.array()) for x in h2.take("rgbd")]
    assert len(firsts) == 4 and np.array_equal(firsts[2], RGBDDataset(ICL, scale=8)[0].depth)
    h3 = Harness(DatasetSource, {"path": str(ICL), "scale": 8, "stop_at_end": True})
    for n in range(6):
        h3.feed("tick", Tick(count=n))
    assert h3.ctx.stop_code == 0
    with pytest.raises(Exception):
        Harness(DatasetSource, {"path": str(ICL), "bogus": 1})
