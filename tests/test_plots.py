"""The matplotlib Fig. 8 / Fig. 9 (ccs_mj.render.plots): files, axes in mm, limits, equal aspect.

Fig. 8 is drawn from a real (small) plan of the paper's scenario, Fig. 9 from two synthetic runs.
The axes are checked against the scene itself: every obstacle sphere (centre ± radius), the
entry and the targets lie inside the 3-D limits, and the box's sides are proportional to the
limits' ranges (1 mm is as long on every axis).
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from PIL import Image  # noqa: E402

from ccs_mj.app.assembly import problem_from_scenario  # noqa: E402
from ccs_mj.cli.entry import main  # noqa: E402
from ccs_mj.core.errors import UserError  # noqa: E402
from ccs_mj.planning.rrtstar import plan_static  # noqa: E402
from ccs_mj.render import plots  # noqa: E402
from ccs_mj.render.paths import load_plan  # noqa: E402
from ccs_mj.render.rundata import load_run, scene_run  # noqa: E402
from ccs_mj.render.synthetic import write_synthetic_run  # noqa: E402
from ccs_mj.scenario import schema as S  # noqa: E402


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    sc = S.load("paper")
    res = plan_static(problem_from_scenario(sc, 2), sc.planner, np.random.default_rng(0), trees=12)
    data = {**res.to_json(), "scenario": "paper", "target": 2}
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(json.dumps(data))
    assert sum(t["valid"] for t in data["trajectories"]) >= 2
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    return (write_synthetic_run(d / "caseI", duration_s=40.0, rate_hz=10.0, case="preop", seed=3),
            write_synthetic_run(d / "caseII", duration_s=40.0, rate_hz=10.0, case="intraop", seed=4))


def _valid_png_pdf(png, pdf):
    with Image.open(png) as im:
        im.verify()
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF-") and b"%%EOF" in data[-64:]
    assert data.count(b"/Type /Page") >= 1


def _limits(ax):
    return np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])


def _check_axes(ax, points, spheres):
    lim = _limits(ax)
    for p in points:
        p = np.asarray(p, float)
        assert np.all(lim[:, 0] <= p) and np.all(p <= lim[:, 1]), (p, lim)
    for c, r in spheres:
        assert np.all(lim[:, 0] <= np.asarray(c) - r) and np.all(np.asarray(c) + r <= lim[:, 1]), (c, r, lim)
    for label in (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()):
        assert "[mm]" in label
    # equal aspect: the box's sides are in the ratio of the data ranges
    ranges = lim[:, 1] - lim[:, 0]
    box = np.asarray(ax.get_box_aspect(), float)
    np.testing.assert_allclose(box / box[0], ranges / ranges[0], rtol=1e-9)


def test_fig8_files_and_axes(plan_path, tmp_path):
    png, pdf = plots.figure_fig8_mpl(plan_path, tmp_path / "f8.png", dpi=60)
    assert (png.name, pdf.name) == ("f8.png", "f8.pdf")
    _valid_png_pdf(png, pdf)
    plan = load_plan(plan_path)
    scene = scene_run("paper", 2)
    fig = plots.fig8_figure(plan, scene)
    try:
        (ax,) = fig.axes
        sc = S.load("paper")
        _check_axes(ax, [sc.entry.position, sc.targets[1].position],
                    [(o.center, o.radius) for o in sc.obstacles])
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        n_valid = sum(t["valid"] for t in plan["trajectories"])
        assert f"feasible trajectories ({n_valid})" in labels
        assert {"insertion point", "chosen trajectory (least cost)"} <= set(labels)
        assert any(lab.startswith("obstacles (5") for lab in labels)
    finally:
        plots.pyplot("test").close(fig)


def test_fig9_files_and_axes(runs, tmp_path):
    png, pdf = plots.figure_fig9_mpl(*runs, tmp_path / "f9", dpi=50)
    _valid_png_pdf(png, pdf)
    loaded = [load_run(r) for r in runs]
    fig = plots.fig9_figure([(r, None, name) for r, name in zip(loaded, ("(a)", "(b)"), strict=True)])
    try:
        assert len(fig.axes) == 2
        for ax in fig.axes:
            for r in loaded:
                _check_axes(ax, [r.tip[0], r.target[0], r.target[-1]],
                            [(c, rad) for c, rad in zip(r.obstacles[-1], r.obstacle_radius, strict=True)])
        np.testing.assert_array_equal(_limits(fig.axes[0]), _limits(fig.axes[1]))  # the same scale in both
        labels = {t.get_text() for t in fig.legends[0].get_texts()}
        assert {"insertion point", "initial target", "final target", "needle tip path"} <= labels
    finally:
        plots.pyplot("test").close(fig)


def test_cli_writes_png_and_pdf(plan_path, runs, tmp_path, capsys):
    assert main(["figure", "fig8-mpl", "--plan", str(plan_path), "--out", str(tmp_path / "a.png"),
                 "--dpi", "40"]) == 0
    assert main(["figure", "fig9-mpl", "--runs", *map(str, runs), "--out", str(tmp_path / "b.png"),
                 "--dpi", "40"]) == 0
    for name in ("a.png", "a.pdf", "b.png", "b.pdf"):
        assert (tmp_path / name).stat().st_size > 1000
    assert main(["figure", "fig8-mpl"]) == 2
    assert "needs --plan" in capsys.readouterr().err
    assert main(["figure", "fig9-mpl", "--runs", *map(str, runs), "--width", "300"]) == 2


def test_without_matplotlib_says_how_to_install(monkeypatch, plan_path, tmp_path):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(UserError, match=r"pip install 'ccs-mj\[plots\]'"):
        plots.figure_fig8_mpl(plan_path, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()
