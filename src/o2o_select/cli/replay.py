"""`o2o` sub-commands (see module docstring of o2o_select.cli)."""

from o2o_select.cli import app  # noqa: F401
