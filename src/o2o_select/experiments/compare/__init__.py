"""A report page comparing selection strategies on curve banks (rliable style).

:func:`compare_report` turns replay records (:func:`o2o_select.experiments.replay.replay`)
into ``report.md`` with

1. the paper's table per budget (:func:`o2o_select.experiments.tables.format_table`);
2. per budget, mean, IQM and median normalised score of every strategy with
   95 % stratified-bootstrap CIs over banks (tasks) x replay seeds (runs);
3. the probability of improvement of each strategy over each baseline, with CIs;
4. a score-versus-budget figure (mean and CI band per strategy), drawn where
   the curve has two points or more (a sweep, or records at several budgets);
5. performance profiles (fraction of runs with normalised score above tau);

plus ``compare.json`` with every number on the page and ``records.json`` with
the records it was computed from (``o2o compare --from-json`` reads it back).
The statistics live in :mod:`o2o_select.experiments.stats`.

Strategies that use the oracle (``best``: the true values of the bank) are
included as references and marked with a dagger; they are never competitors.

Caveat on the CIs: replay seeds pair strategies (common random numbers), but
the bootstrap, like rliable's, resamples each strategy's runs independently.
The normalised score is relative to the oracle *at that budget*, so a curve in
the score-versus-budget figure can fall while the raw value rises.
"""

from __future__ import annotations

from o2o_select.experiments.compare.figures import (
    MIN_CURVE_POINTS,
    plot_profiles,
    plot_score_vs_budget,
    score_vs_budget_figure,
)
from o2o_select.experiments.compare.numbers import TAUS
from o2o_select.experiments.compare.page import FORMAT, compare_report
from o2o_select.experiments.compare.records import (
    ORACLE_MARK,
    REQUIRED_KEYS,
    check_records,
    is_oracle,
    label,
    score_grid,
    strategy_order,
)
from o2o_select.experiments.compare.sweep import (
    bank_labels,
    max_budget,
    replay_labelled,
    replay_with_sweep,
    sweep_iterations,
)

__all__ = [
    "FORMAT",
    "MIN_CURVE_POINTS",
    "ORACLE_MARK",
    "REQUIRED_KEYS",
    "TAUS",
    "bank_labels",
    "check_records",
    "compare_report",
    "is_oracle",
    "label",
    "max_budget",
    "plot_profiles",
    "plot_score_vs_budget",
    "replay_labelled",
    "replay_with_sweep",
    "score_grid",
    "score_vs_budget_figure",
    "strategy_order",
    "sweep_iterations",
]
