"""The startup benchmark reports `study --help` beside the interpreter's own start (no timing is asserted)."""

import subprocess
import sys

from study.bench import startup


def test_startup_bench_reports_the_help_beside_a_bare_start():
    figures = startup.run(quick=True)
    assert set(figures) == {"help_startup_s"}
    fig = figures["help_startup_s"]
    assert fig["median"] > 0 and fig["baseline"]["median"] > 0 and fig["baseline"]["name"] and fig["repeats"] == 3
    # the listing loads fewer modules than numpy alone does (it imports no command module)
    numpy = subprocess.run([sys.executable, "-c", "import sys, numpy; print(len(sys.modules))"],
                           capture_output=True, text=True, check=True)
    assert 0 < fig["modules"] < int(numpy.stdout)
