"""Shared fixtures: small, fast scenarios built from the shipped maps."""

from __future__ import annotations

import os

import matplotlib
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
matplotlib.use("Agg")


@pytest.fixture(scope="session")
def ch3():
    from trajopt_sat.scenario import builtin_scenario

    return builtin_scenario("ch3")


@pytest.fixture(scope="session")
def ch3_short():
    """The Chapter 3 scenario cut to 20 minutes at 120 samples/h (40 steps)."""
    from trajopt_sat import units
    from trajopt_sat.scenario import builtin_scenario

    return builtin_scenario("ch3", samples_per_hour=120).replace(duration=20 * units.MIN)


@pytest.fixture(scope="session")
def park():
    from trajopt_sat.scenario import builtin_scenario

    return builtin_scenario("park")


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """Benchmarks run in one process: ``--benchmark-only`` / ``--benchmark-enable`` turn off the ``-n 2`` of the
    pytest settings (timings taken beside another test process would measure the other process too)."""
    timing = config.getoption("benchmark_only", False) or config.getoption("benchmark_enable", False)
    if timing and getattr(config.option, "numprocesses", None):
        config.option.numprocesses = 0
        config.option.dist = "no"
        config.option.tx = []
