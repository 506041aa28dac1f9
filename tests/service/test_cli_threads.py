"""The commands whose estimates must be reproducible run with one BLAS thread."""

from __future__ import annotations

import subprocess
import sys

import pytest

PROBE = """
import sys, types
from threadpoolctl import threadpool_info
import flutterwatch.cli as cli
mod = types.ModuleType("probe")
mod.add_arguments = lambda p: None
def run(args):
    import numpy  # the command's own imports load BLAS
    print(max((i["num_threads"] for i in threadpool_info()
                                  if i["user_api"] == "blas"), default=0))
    return 0
mod.run = run
real = cli.importlib.import_module
cli.importlib.import_module = lambda name: mod if name.startswith("flutterwatch.commands.") else real(name)
sys.exit(cli.main([sys.argv[1]]))
"""


@pytest.mark.parametrize("command", ["identify", "monitor", "replay"])
def test_reproducible_commands_pin_blas_to_one_thread(command):
    # OPENBLAS_NUM_THREADS=2: without the pin the probe would report 2 threads on this machine
    env = {"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "PATH": ""}
    r = subprocess.run(
        [sys.executable, "-c", PROBE, command],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "1"


def test_the_probe_sees_more_threads_without_the_pin():
    env = {"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "PATH": ""}
    r = subprocess.run(
        [sys.executable, "-c", PROBE, "predict"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "2"
