"""A short libFuzzer run of the C parser (the long one is `make -C firmware fuzz`)."""

import shutil
import subprocess

from conftest import FIRMWARE
from support import require


def test_libfuzzer_short_run():
    require(shutil.which("clang") is not None, "clang (Debian: clang libclang-rt-14-dev)")
    res = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "fuzz", "FUZZ_SECONDS=4"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "Done" in res.stdout and "stat::number_of_executed_units" in res.stdout
