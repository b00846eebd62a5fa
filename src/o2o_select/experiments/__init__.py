"""Experiments: replaying strategies on curve banks, tables, figures and live runs.

Plotting needs the ``plots`` extra (matplotlib), imported inside the plotting
functions only, so the rest of the package stays importable without it.
"""
