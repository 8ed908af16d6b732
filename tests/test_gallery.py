"""``ccs-mj gallery``: every still preview is made from the current code and its sidecar JSON states the
numbers the code computes for the same inputs (the runs' summary.json and log.npz, the plan, paper.toml).

The sources are the real ones (paper scenario, target 1, seed 0: a plan, Case I and Case II runs, the PD
tuning); the figures are drawn at half size, the videos are left out.
"""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from PIL import Image  # noqa: E402

from ccs_mj.cli.gallery import FIGURES, ITEMS, make_gallery  # noqa: E402
from ccs_mj.render.paths import trajectory_points  # noqa: E402

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def gallery(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("gallery")
    out, src = root / "previews", root / "src"
    written = make_gallery(out, src, FIGURES, small=True, log=lambda s: None)
    assert [p.name for p in written] == [n for n in ITEMS if n in FIGURES]
    return out, src


def _side(out: Path, name: str) -> dict:
    doc = json.loads((out / name).with_suffix(".json").read_text())
    assert doc["image"] == name
    return doc


def _log_numbers(run_dir: Path) -> dict:
    """The same numbers, computed here straight from the run's own files."""
    summary = json.loads((run_dir / "summary.json").read_text())
    with np.load(run_dir / "log.npz") as z:
        n = int(np.argmax(z["phase"] > 0)) or len(z["phase"])  # the insertion's rows (dwell and retraction follow)
        tip, target, desired = z["tip"][:n, :3], z["target"][:n], z["desired"][:n]
    err = np.linalg.norm(tip - desired, axis=1)
    return {"summary": summary, "final": float(np.linalg.norm(tip[-1] - target[-1])),
            "mean": float(np.nanmean(err)), "max": float(np.nanmax(err)), "tip0": tip[0], "target0": target[0]}


def test_every_still_preview_is_an_image_with_its_sidecar(gallery):
    out, _ = gallery
    for name in FIGURES:
        with Image.open(out / name) as im:
            im.verify()
        assert (out / name).with_suffix(".json").is_file()
    assert not list(out.glob("*.pdf"))  # the previews keep no PDF


@pytest.mark.parametrize("name", ["fig9.png", "fig9-mpl.png", "errors.png"])
def test_fig9_and_errors_state_the_runs_final_target_error_and_tracking_error(gallery, name):
    out, src = gallery
    doc = _side(out, name)
    panels = doc["panels"] if "panels" in doc else doc["runs"]
    assert [p["case"] for p in panels] == ["preop", "intraop"]
    for p, case in zip(panels, ("preop", "intraop"), strict=True):
        ref = _log_numbers(src / f"{case}-t1")
        # the co-simulation's own number, and the log's last sample, agree with what the figure states
        assert p["final_target_error_mm"] == ref["summary"]["target_error_mm"]
        assert p["final_target_error_mm"] == pytest.approx(ref["final"], abs=1e-9)
        assert p["tracking_error_mm"]["mean"] == pytest.approx(ref["mean"], rel=1e-12)
        assert p["tracking_error_mm"]["max"] == pytest.approx(ref["max"], rel=1e-12)
        np.testing.assert_allclose(p["insertion_point_mm"], ref["tip0"], atol=1e-12)
        np.testing.assert_allclose(p["initial_target_mm"], ref["target0"], atol=1e-12)
        if "caption" in p:  # the pixel figure's caption is made from these numbers
            assert f"final target error {ref['summary']['target_error_mm']:.2f} mm" in p["caption"]
    assert panels[0]["final_target_error_mm"] > 1.0 > panels[1]["final_target_error_mm"]  # Case I misses


@pytest.mark.parametrize("name", ["fig8.png", "fig8-mpl.png"])
def test_fig8_states_the_plans_feasible_count_and_chosen_trajectory(gallery, name):
    out, src = gallery
    doc = _side(out, name)
    plan = json.loads((src / "plan-t1" / "plan.json").read_text())
    assert doc["trajectories"] == len(plan["trajectories"])
    assert doc["feasible"] == sum(bool(t["valid"]) for t in plan["trajectories"]) > 0
    assert doc["best"] == plan["best"]
    best = trajectory_points(plan["trajectories"][plan["best"]])
    np.testing.assert_allclose(doc["chosen_start_mm"], best[0])
    np.testing.assert_allclose(doc["chosen_end_mm"], best[-1])
    if name == "fig8.png":
        assert doc["caption"].startswith(f"Fig. 8  {doc['feasible']} feasible trajectories")


@pytest.mark.parametrize(("name", "at", "line"), [("composed.png", 0.62, 0), ("case2-frame.png", 0.69, 1)])
def test_frames_state_the_hud_of_their_sample(gallery, name, at, line):
    out, src = gallery
    doc = _side(out, name)
    with np.load(src / "intraop-t1" / "log.npz") as z:
        t, depth = z["t"], z["joints"][:, 0]
        err = np.linalg.norm(z["tip"][:, :3] - z["desired"], axis=1)
        t_arrival = t[(int(np.argmax(z["phase"] > 0)) or len(t)) - 1]  # a moment of the insertion
    i = doc["frame_index"]
    assert doc["t_s"] == float(t[i]) and abs(t[i] - at * t_arrival) <= float(np.max(np.diff(t)))
    assert doc["depth_mm"] == float(depth[i]) and doc["tracking_error_mm"] == pytest.approx(err[i], rel=1e-12)
    assert f"depth {depth[i]:6.1f} mm" in doc["hud"][line]


def test_pd_tuning_preview_states_paper_toml_gains(gallery):
    out, _ = gallery
    doc = _side(out, "pd_tuning.png")
    stored = tomllib.loads(resources.files("ccs_mj.scenario.builtin").joinpath("paper.toml").read_text())["joints"]
    for j in doc["joints"]:
        after = next(s for s in j["sets"] if s["label"] == "after")
        assert float(f"{after['kp']:.6g}") == stored[j["joint"]]["kp"]
        assert float(f"{after['kd']:.6g}") == stored[j["joint"]]["kd"]
        assert j["units"]["kp"] in ("N/m", "N·m/rad")


def test_a_caption_wider_than_its_panel_wraps_inside_it():
    from ccs_mj.render.figures import _caption, caption_lines
    from ccs_mj.render.hud import _font

    text = "(b) Case II (intraoperative replanning)   final target error 0.04 mm   mean tracking error 0.00 mm"
    size = 720 // 32  # the caption's font at fig9's default 960x720 panel
    font = _font(size)
    assert font.getbbox(text)[2] > 960 - size  # one line would run past the right edge
    lines = caption_lines(text, 960, font, size // 2)
    assert lines == ["(b) Case II (intraoperative replanning)   final target error 0.04 mm",
                     "mean tracking error 0.00 mm"]
    assert all(font.getbbox(ln)[2] + size <= 960 for ln in lines)
    img = _caption(np.zeros((720, 960, 3), np.uint8), text)
    assert img[:, -2:].max() == 0  # nothing drawn in the last columns


def test_gallery_refuses_unknown_items_and_a_file_as_folder_before_any_work(tmp_path, capsys):
    from ccs_mj.cli.entry import main

    assert main(["gallery", "--only", "fig10", "--out", str(tmp_path / "p")]) == 2
    assert "fig10.png" in capsys.readouterr().err
    (tmp_path / "f").write_text("")
    assert main(["gallery", "--out", str(tmp_path / "f")]) == 2
    assert "--out" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()
