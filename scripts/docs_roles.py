"""A griffe extension for the docs site: Sphinx roles in docstrings as Markdown code.

The docstrings are numpydoc and cross-reference with Sphinx roles
(``:class:`~o2o_select.core.ledger.BudgetLedger```), which mkdocstrings does
not read.  Before a docstring is parsed, each role becomes inline code: the
target's last component with a leading ``~`` (as Sphinx shows it), else the
whole target.  mkdocs.yml loads it (``extensions: [scripts/docs_roles.py]``).
"""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|attr|data|mod|exc|obj|const|term):`([^`]+)`")


def _shown(target: str) -> str:
    """What Sphinx would print for a role's target."""
    target = target.strip()
    explicit = re.fullmatch(r"(.*?)\s*<([^>]+)>", target)  # :class:`title <target>`
    if explicit:
        return explicit.group(1)
    if target.startswith("~"):
        return target[1:].rsplit(".", 1)[-1]
    return target.lstrip("!")


def roles_to_code(text: str) -> str:
    """``text`` with every Sphinx role written as inline code.

    Examples
    --------
    >>> roles_to_code("a :class:`~o2o_select.core.ledger.BudgetLedger` and :attr:`limit`")
    'a `BudgetLedger` and `limit`'
    """
    return _ROLE.sub(lambda m: f"`{_shown(m.group(1))}`", text)


class SphinxRolesAsCode(Extension):
    """Rewrite Sphinx roles in every docstring griffe loads."""

    def on_instance(self, *, obj: Any, **kwargs: Any) -> None:
        """Griffe hook: an object was loaded; convert its docstring's roles."""
        if obj.docstring is not None:
            obj.docstring.value = roles_to_code(obj.docstring.value)
