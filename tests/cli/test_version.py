"""``o2o --version``: the versions a result depends on, read without importing them."""

from __future__ import annotations

import subprocess
import sys
from importlib import metadata

import o2o_select
from o2o_select import cli
from o2o_select.cli import format_versions, main, versions


def test_version_prints_the_stack_and_exits_0(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    lines = dict(line.split(None, 1) for line in out.strip().splitlines())
    assert lines["o2o-select"] == o2o_select.__version__
    for name in ("d3rlpy", "arch", "torch", "gymnasium"):
        assert lines[name] == metadata.version(name), name
    assert lines["python"] == sys.version.split()[0]
    # What a replay's last digits depend on (benchmarks/results/replay-drift.md).
    assert lines["cpu"] and lines["blas"] != "not found" and "threads)" in lines["blas"]


def test_missing_distribution_reads_not_installed(monkeypatch):
    monkeypatch.setattr(cli, "VERSION_DISTRIBUTIONS", ("o2o-select", "no-such-distribution-o2o"))
    v = versions()
    assert v["no-such-distribution-o2o"] == "not installed"
    assert "no-such-distribution-o2o  not installed" in format_versions(v)


def test_version_imports_no_torch():
    code = (
        "import sys; from o2o_select.cli import main; rc = main(['--version']); "
        "print('torch' in sys.modules, 'd3rlpy' in sys.modules, rc)"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert r.stdout.strip().splitlines()[-1] == "False False 0"
