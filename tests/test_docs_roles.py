"""The docs site's griffe extension writes Sphinx roles in docstrings as Markdown code."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "docs_roles.py"
_spec = importlib.util.spec_from_file_location("docs_roles", _PATH)
assert _spec is not None and _spec.loader is not None
docs_roles = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(docs_roles)


@pytest.mark.parametrize(
    ("text", "want"),
    [
        (":class:`~o2o_select.core.ledger.BudgetLedger`", "`BudgetLedger`"),
        (":func:`o2o_select.create_selection`", "`o2o_select.create_selection`"),
        (":meth:`Selection.ask` then :attr:`limit`", "`Selection.ask` then `limit`"),
        (":py:data:`RECOMMENDED`", "`RECOMMENDED`"),
        (":class:`the ledger <o2o_select.core.ledger.BudgetLedger>`", "`the ledger`"),
        ("``literal`` and `code` stay", "``literal`` and `code` stay"),
    ],
)
def test_roles_become_code(text: str, want: str) -> None:
    assert docs_roles.roles_to_code(text) == want


def test_extension_rewrites_loaded_docstrings() -> None:
    import griffe

    src = Path(__file__).resolve().parents[1] / "src"
    ext = griffe.load_extensions(docs_roles.SphinxRolesAsCode())
    mod = griffe.load("o2o_select.core.ledger", search_paths=[str(src)], extensions=ext)
    doc = mod["BudgetLedger"].docstring.value
    assert ":attr:" not in doc and ":class:" not in doc
    assert "`BudgetExceededError`" in doc
