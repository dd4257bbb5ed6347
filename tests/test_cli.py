"""The CLI's contract: one sentence and a non-zero exit for bad input, never a traceback."""

import subprocess
import sys


def run_study(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "study", *args], capture_output=True, text=True)


def test_help_lists_subcommands():
    result = run_study("--help")
    assert result.returncode == 0
    assert "bench" in result.stdout


def test_unknown_bench_area_is_one_sentence():
    result = run_study("bench", "--only", "no-such-area")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "unknown benchmark area" in result.stderr
