"""The figures: valid PNG and SVG files, and the within-subject error bars."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest
from scipy.stats import t as t_dist

from analysis import charts

CONDITIONS = ["spring", "torque_map", "current_based"]


def _ratings(n=6, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        for f in ["realism", "stability"]:
            for j, c in enumerate(CONDITIONS):
                rows.append({"participant_id": f"sub-{i:02d}", "condition": c, "factor": f,
                             "rating": float(np.clip(round(3 + 2 * j + rng.normal(0, 1)), 1, 10))})
    return pd.DataFrame(rows)


def test_cousineau_morey_for_two_conditions_is_the_paired_interval_over_root_two():
    rng = np.random.default_rng(4)
    wide = rng.normal(5, 2, (8, 2)) + rng.normal(0, 3, (8, 1))  # large subject offsets
    d = wide[:, 0] - wide[:, 1]
    paired = t_dist.ppf(0.975, 7) * d.std(ddof=1) / math.sqrt(8)
    assert charts.cousineau_morey_ci(wide) == pytest.approx([paired / math.sqrt(2)] * 2)


def test_cousineau_morey_ignores_subject_offsets():
    profile = np.array([2.0, 5.0, 7.0])
    offsets = np.array([[0.0], [3.0], [-2.0], [1.0]])
    assert charts.cousineau_morey_ci(profile + offsets) == pytest.approx([0.0, 0.0, 0.0])
    assert np.isnan(charts.cousineau_morey_ci(np.ones((1, 3)))).all()


def test_evaluation_chart_renders_valid_png_and_svg():
    fig = charts.evaluation_chart(_ratings(), CONDITIONS, ["realism", "stability"], (1, 10))
    png = charts.render(fig, "png")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    svg = charts.render(fig, "svg")
    root = ET.fromstring(svg)
    assert root.tag.endswith("svg")
    assert charts.render(fig, "svg") == svg  # reproducible bytes


def test_other_charts_render():
    t = np.linspace(0, 2, 200)
    sweeps = [{"condition": c, "frequency_hz": f, "theta": np.sin(t), "tau": -np.cos(t)}
              for c in CONDITIONS for f in (0.5, 1.0)]
    returns = [{"condition": c, "t": t, "theta_norm": np.exp(-t)} for c in CONDITIONS]
    walls = [{"condition": c, "depth": np.linspace(-0.05, 0.02, 50), "wall_torque": np.linspace(0, 1, 50)}
             for c in CONDITIONS[:2]]
    figures = [charts.paired_chart(_ratings(), CONDITIONS, ["realism"], None), charts.loops_chart(sweeps, CONDITIONS),
               charts.return_chart(returns, CONDITIONS), charts.wall_chart(walls, CONDITIONS)]
    for fig in figures:
        assert charts.render(fig, "png")[:4] == b"\x89PNG"
    assert len([ax for ax in figures[3].axes if ax.get_visible()]) == 2  # only conditions with lock data


def test_colours_and_labels():
    cols = charts.colours(["spring", "new_law", "current_based"])
    assert cols["spring"] == charts.CONDITION_COLOURS["spring"] and cols["new_law"] == charts.FALLBACK_COLOURS[0]
    assert charts.label("current_based") == "Measured-current-based"
    assert charts.label("realism", {"realism": "Realism"}) == "Realism"
    assert charts.label("my_factor") == "my factor"


def test_decimate_bounds_the_points():
    x = np.arange(10_000)
    (d,) = charts.decimate(x, limit=600)
    assert len(d) <= 600 and d[0] == 0
