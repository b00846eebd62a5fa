"""Usage errors of the *installed* ``o2o`` script: click's message, exit status 2, no traceback.

Every command group and sub-command is listed from the typer app itself, so a
new command is covered without editing this file.  Each case runs the console
script in a subprocess (whatever typer/click the environment holds, vendored
``typer._click`` or the separate ``click``) with arguments that fail while
parsing, before any work: unknown option, missing required argument/option,
missing option value, wrong type.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import types
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import typer

from o2o_select.cli import _register, app


def o2o_script() -> str:
    """The installed ``o2o`` console script: next to this interpreter, else on PATH."""
    here = Path(sys.executable).parent / "o2o"
    if here.is_file():
        return str(here)
    found = shutil.which("o2o")
    if found is None:
        pytest.skip("the o2o console script is not installed (pip install -e .)")
    return found


def run_o2o(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``o2o ARGS`` in ``cwd``; never waits on a terminal (stdin closed, no colours)."""
    env = {**os.environ, "NO_COLOR": "1", "TERM": "dumb", "COLUMNS": "100"}
    return subprocess.run(
        [o2o_script(), *args],
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def _typer_commands(
    tapp: typer.Typer, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], Callable[..., Any] | None]]:
    """(path, python function) of every command, groups as (path, None), depth first."""
    for info in tapp.registered_commands:
        fn = info.callback
        name = info.name or (fn.__name__.replace("_", "-") if fn is not None else "")
        yield (*path, name), fn
    for group in tapp.registered_groups:
        if group.typer_instance is not None and group.name:
            yield (*path, group.name), None
            yield from _typer_commands(group.typer_instance, (*path, group.name))


def _base_type(hint: Any) -> Any:
    """``int`` for ``int``, ``int | None``, ``list[int]``, ``list[int] | None``; else the hint."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _base_type(args[0]) if len(args) == 1 else hint
    if origin is list:
        return _base_type(typing.get_args(hint)[0])
    return hint


def _click_command(path: tuple[str, ...]) -> Any:
    cmd: Any = typer.main.get_command(app)
    for name in path:
        cmd = cmd.commands[name]
    return cmd


def usage_cases() -> list[tuple[str, list[str], str]]:
    """(case id, argv, expected fragment of the error, lower case) for every command."""
    _register()
    cases: list[tuple[str, list[str], str]] = [
        ("o2o:unknown-command", ["nosuch"], "no such command"),
        ("o2o:unknown-option", ["--no-such-option"], "no such option"),
    ]
    for path, fn in _typer_commands(app):
        tag = " ".join(path)
        if fn is None:  # a group
            cases.append((f"{tag}:unknown-command", [*path, "nosuch"], "no such command"))
            continue
        hints = typing.get_type_hints(fn)
        params = [p for p in _click_command(path).params if p.name in hints]
        cases.append((f"{tag}:unknown-option", [*path, "--no-such-option"], "no such option"))
        if any(p.required for p in params):
            cases.append((f"{tag}:missing-required", list(path), "missing"))
        options = [
            p
            for p in params
            if p.param_type_name == "option"
            and not getattr(p, "is_flag", False)
            and hints[p.name] is not bool
        ]
        if options:
            opt = max(options[0].opts, key=len)
            cases.append((f"{tag}:missing-value", [*path, opt], "requires an argument"))
        numeric = [p for p in options if _base_type(hints[p.name]) in (int, float)]
        if numeric:
            opt = max(numeric[0].opts, key=len)
            cases.append((f"{tag}:wrong-type", [*path, opt, "abc"], "invalid value"))
    return cases


CASES = usage_cases()


def test_every_command_is_covered():
    ids = {c[0] for c in CASES}
    for cmd in (
        "demo",
        "run",
        "replay",
        "compare",
        "plot",
        "evaluate",
        "export",
        "experiment",
        "dataset make",
        "dataset info",
        "bank synth",
        "bank validate",
        "bank info",
        "bank build",
    ):
        assert f"{cmd}:unknown-option" in ids, cmd
    for cmd in ("bank", "dataset"):
        assert f"{cmd}:unknown-command" in ids
    kinds = {c[0].split(":")[1] for c in CASES}
    assert kinds == {
        "unknown-command",
        "unknown-option",
        "missing-required",
        "missing-value",
        "wrong-type",
    }


@pytest.mark.parametrize(("argv", "fragment"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_usage_error_is_a_usage_message(argv, fragment, tmp_path):
    r = run_o2o(argv, tmp_path)
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Usage:" in r.stderr or "Error" in r.stderr, r.stderr
    assert fragment in r.stderr.lower(), r.stderr
    assert not any(tmp_path.iterdir()), "a usage error must fail before doing any work"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run"], "error: missing --env, --dataset, --budget"),  # --resume DIR may replace them
        # -J / -M are not required: [bank]'s defaults are o2o experiment's (BankConfig)
        (["bank", "build", "-o", "b.json.gz"], "error: missing --env, --dataset (or give"),
        (["compare"], "error: give at least one curve bank"),  # --from-json may replace BANKS
    ],
)
def test_inputs_optional_for_click_are_refused_before_work(argv, message, tmp_path):
    r = run_o2o(argv, tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert message in r.stderr
    assert not any(tmp_path.iterdir())


def test_no_arguments_prints_help_without_traceback(tmp_path):
    r = run_o2o([], tmp_path)
    assert "Traceback" not in r.stderr
    assert r.returncode in (0, 2)  # click < 8.2 exits 0 here, later clicks 2
    assert "Usage:" in r.stdout + r.stderr


def test_bank_build_out_that_names_a_bank_file_is_refused(tmp_path):
    # bank build's -o is the bank file and --out the run folder; a bank-file name given to
    # --out would otherwise become a folder of that name.
    argv = ["bank", "build", "--env", "Pendulum-v1", "--dataset", "random"]
    r = run_o2o([*argv, "-o", "b.json.gz", "--out", "x.json.gz"], tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "--out x.json.gz: that is the run folder; the bank file is -o/--output" in r.stderr
    assert not any(tmp_path.iterdir())
