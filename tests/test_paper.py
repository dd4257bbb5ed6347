"""`study paper`: the figures and paper.json with the required keys (a quick run), and its errors."""

import json
import math
import subprocess
import sys

import pytest

from study.cli import main

REQUIRED = ("tracking_error_rad", "tracking_error_rms_rad", "hysteresis_deg", "free_control_overshoot_deg",
            "wall_peak_torque_nm", "motions")


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--out", str(out), "--quick"]) == 0
    return out


def test_writes_the_figures_and_paper_json(paper_dir):
    nums = json.loads((paper_dir / "paper.json").read_text())
    for key in REQUIRED:
        assert key in nums, key
    for fig in range(8, 18):
        assert any(name.startswith(f"fig{fig:02d}") for name in nums["figures"]), fig
    for name in nums["figures"]:
        data = (paper_dir / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert set(nums["hysteresis_deg"]) >= {"spring", "torque_map", "current_based"}
    assert set(nums["free_control_overshoot_deg"]) == {"without_tfc", "with_tfc"}
    for key in ("tracking_error_rad", "hysteresis_deg", "free_control_overshoot_deg", "wall_peak_torque_nm"):
        assert key in nums["motions"], key


def test_numbers_are_physical(paper_dir):
    nums = json.loads((paper_dir / "paper.json").read_text())
    assert 0 < nums["tracking_error_rms_rad"] <= nums["tracking_error_rad"]
    assert nums["hysteresis_deg"]["spring"] == pytest.approx(0.0, abs=1e-6)  # a static spring has no loop
    # eq. (10): K_lock times the overtravel, less the wall damping while moving in
    assert nums["wall_peak_torque_nm"] == pytest.approx(50 * math.radians(nums["wall_penetration_deg"]), rel=0.05)
    assert all(c["verdict"].startswith(("reproduced", "NOT reproduced")) for c in nums["claims"])


def test_out_must_be_a_folder(tmp_path):
    target = tmp_path / "a-file"
    target.write_text("keep me")
    result = subprocess.run([sys.executable, "-m", "study", "paper", "--out", str(target)],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "is not a folder" in result.stderr
    assert target.read_text() == "keep me"
