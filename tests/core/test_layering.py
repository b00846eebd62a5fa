"""The decision core knows nothing of torch, gymnasium or d3rlpy (a subprocess checks)."""

import subprocess
import sys


def test_core_and_replay_import_no_rl_stack():
    code = (
        "import sys, pkgutil, importlib, o2o_select.core as c\n"
        "for m in pkgutil.walk_packages(c.__path__, 'o2o_select.core.'):\n"
        "    importlib.import_module(m.name)\n"
        "import o2o_select.experiments.replay, o2o_select.experiments.tables\n"
        "from o2o_select.cli import main\n"
        "bad = [m for m in ('torch', 'gymnasium', 'd3rlpy', "
        "'pybullet', 'ray', 'matplotlib') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_testing_imports_no_rl_stack_and_no_test_framework_until_a_check_runs():
    code = (
        "import sys, o2o_select.testing\n"
        "bad = [m for m in ('torch', 'gymnasium', 'd3rlpy', 'hypothesis', 'pytest') "
        "if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
