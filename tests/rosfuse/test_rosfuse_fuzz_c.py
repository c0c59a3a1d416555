"""A short libFuzzer run of the C parser (the long one is `make -C firmware fuzz`)."""

import os
import shutil
import subprocess

import pytest

from conftest import FIRMWARE


def test_libfuzzer_short_run():
    if not shutil.which("clang"):
        if os.environ.get("VAPLAN_REQUIRE_SERVICES"):
            pytest.fail("clang is required in CI (Debian: clang libclang-rt-14-dev)")
        pytest.skip("clang not installed")
    res = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "fuzz", "FUZZ_SECONDS=4"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "Done" in res.stdout and "stat::number_of_executed_units" in res.stdout
