"""The plant benchmark reports its figures beside same-run baselines (no timing is asserted)."""

from study.bench import plant


def test_plant_bench_reports_its_figures_with_baselines():
    figures = plant.run(quick=True)
    assert set(figures) == {"sim_realtime_factor", "sim_realtime_factor_python", "sim_compile_s", "tick_us_p99"}
    for name, fig in figures.items():
        assert fig["median"] > 0 and fig["baseline"]["median"] > 0 and fig["baseline"]["name"]
        assert fig["target"] and fig["unit"] and fig["repeats"] >= (1 if name == "sim_compile_s" else 3)
    assert figures["sim_realtime_factor"]["kernel"] == "numba"
