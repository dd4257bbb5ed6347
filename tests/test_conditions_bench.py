"""The plant benchmark reports its figures beside same-run baselines (no timing is asserted)."""

from study.bench import plant


def test_plant_bench_reports_both_figures_with_baselines():
    figures = plant.run(quick=True)
    assert set(figures) == {"sim_realtime_factor", "tick_us_p99"}
    for fig in figures.values():
        assert fig["median"] > 0 and fig["baseline"]["median"] > 0 and fig["baseline"]["name"]
        assert fig["target"] and fig["unit"] and fig["repeats"] >= 3
