"""The README and the docs teach code that runs: their Python examples are executed here.

The README's example and the code blocks of ``docs/own-system.md`` are run as
written (a page's blocks in order, in one namespace, as a reader would paste
them); a block right after a ``<!-- not run: ... -->`` line is one that needs
optional extras and is left out.  The README's set-up commands and command
table are checked against ``scripts/setup.sh``, ``.ci/run`` and the CLI.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
OWN_SYSTEM = ROOT / "docs" / "own-system.md"

_BLOCK = re.compile(r"^```python\n(.*?)^```$", re.M | re.S)
_NOT_RUN = re.compile(r"<!-- not run: [^>]*-->\s*\Z")


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a markdown file, without those marked ``not run``."""
    text = path.read_text(encoding="utf-8")
    return [m.group(1) for m in _BLOCK.finditer(text) if not _NOT_RUN.search(text[: m.start()])]


def run_blocks(blocks: list[str], where: Path) -> tuple[dict[str, object], str]:
    """Execute ``blocks`` in order in one fresh namespace; return it and what they printed."""
    ns: dict[str, object] = {"__name__": "__main__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for k, code in enumerate(blocks):
            exec(compile(code, f"{where.name}[python block {k}]", "exec"), ns)  # noqa: S102
    return ns, out.getvalue()


def test_python_blocks_are_found_and_markers_respected(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(
        "text\n```python\nx = 1\n```\n<!-- not run: needs extras -->\n```python\n"
        "raise SystemExit\n```\n```python\ny = x + 1\n```\n"
    )
    assert python_blocks(page) == ["x = 1\n", "y = x + 1\n"]
    ns, _ = run_blocks(python_blocks(page), page)
    assert ns["y"] == 2


def test_readme_python_example_runs() -> None:
    blocks = python_blocks(README)
    assert len(blocks) == 1, "the README has one Python example"
    ns, printed = run_blocks(blocks, README)
    import o2o_select

    sel = ns["sel"]
    best = ns["best"]
    assert isinstance(sel, o2o_select.Selection) and sel.is_done
    assert best == sel.result()
    assert best.spent <= best.budget == 12_000  # the budget is a hard limit
    assert best.name in ("cql", "iql", "bc")
    assert sel.history, "the selection did online work"
    assert printed.startswith(f"deploy {best.name} after {best.checkpoint} iterations")


def test_own_system_guide_runs() -> None:
    blocks = python_blocks(OWN_SYSTEM)
    assert len(blocks) >= 5
    ns, printed = run_blocks(blocks, OWN_SYSTEM)
    import o2o_select

    res = ns["res"]
    assert isinstance(res, o2o_select.SelectionResult) and res.spent <= 12_000
    # The resumed twin replayed every step of the first selection and charged nothing new.
    again = ns["again"]
    assert again.spent == res.spent and len(again.replayed) > 0
    # The three wrong tells were each refused in one line.
    refusals = [line for line in printed.splitlines() if line.startswith("refused: ")]
    assert len(refusals) == 3
    assert ns["picked"].spent <= 12_000


def _readme_commands() -> list[str]:
    block = re.search(r"^```bash\n(.*?)^```$", README.read_text(encoding="utf-8"), re.M | re.S)
    assert block is not None, "the README opens with its set-up commands"
    return [line.split("#")[0].strip() for line in block.group(1).splitlines() if line.strip()]


def test_readme_opens_with_the_two_setup_commands() -> None:
    setup, tests = _readme_commands()
    assert setup == "bash scripts/setup.sh && .venv/bin/o2o demo"
    assert tests == "bash scripts/setup.sh && .venv/bin/python -m pytest -n 2"
    assert (ROOT / "scripts" / "setup.sh").is_file()
    # CI runs the README's test command after the same set-up script.
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "bash scripts/setup.sh" in ci
    assert tests.split("&& ")[1] in ci


def test_readme_command_table_names_real_commands() -> None:
    import typer

    from o2o_select.cli import _register, app

    _register()
    group = typer.main.get_command(app)
    text = README.read_text(encoding="utf-8")
    table = text[text.index("## Commands") : text.index("## What the evidence says")]
    named = set(re.findall(r"`o2o ([a-z]+)", table))
    assert {"demo", "run", "replay", "experiment"} <= named
    assert named <= set(group.commands), named - set(group.commands)  # type: ignore[attr-defined]
