"""Held-out-view fit on the shared ICL-NUIM frames (small resolution, few iterations)."""
import sys
from pathlib import Path

import pytest
import torch

from operators.common.data import shared_data

ICL = shared_data("icl-livingroom-5")   # $ATLAS_FLOW_DATA or ../shared/data beside the checkout
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
torch.set_num_threads(1)


@pytest.mark.skipif(not ICL.is_dir(), reason="shared ICL data not present")
def test_fit_frames_render_held_out_view():
    from eval_map import evaluate
    from operators.mapper.mapping import MapperConfig
    res = evaluate(str(ICL), ["4"], "5", MapperConfig(width=80, height=60, iterations=5))
    res.pop("_images")
    assert 0.3 < res["coverage"] < 0.7          # frame 4 sees roughly half of view 5
    assert res["psnr_db"] > 24.0 and res["ssim"] > 0.7
    assert res["depth_rmse_m"] < 0.12


def test_eval_cli_writes_json(tmp_path):
    if not ICL.is_dir():
        pytest.skip("shared ICL data not present")
    import json

    from eval_map import main
    out = tmp_path / "m.json"
    assert main(["--dataset", str(ICL), "--train", "4", "--test", "5", "--iters", "2", "--width", "40", "--height", "30",
                 "--json", str(out), "--render", str(tmp_path / "r.png")]) == 0
    res = json.loads(out.read_text())
    assert set(res) >= {"psnr_db", "ssim", "depth_rmse_m", "coverage"}
    assert (tmp_path / "r.png").is_file()
    assert main(["--dataset", str(ICL), "--train", "9", "--test", "5"]) == 2
