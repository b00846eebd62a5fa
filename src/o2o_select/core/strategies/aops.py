"""Cross-candidate sharing (the paper's second open direction): a GP prior over policies.

As in active offline policy selection (A-OPS; Konyushova et al., NeurIPS
2021), the pretrained policies' values are modelled jointly by a GP whose
kernel compares what the policies *do*: an RBF kernel on their greedy actions
at a fixed sample of dataset states (a bank's ``probe_actions``), plus a
white-noise term for evaluation noise (scikit-learn's
``GaussianProcessRegressor``; hyperparameters by marginal likelihood).  Each
evaluation of one policy then informs the estimates of similar ones.

The strategy spends ``explore_fraction`` of the budget on evaluations chosen
by GP-UCB (``mean + beta * sd``; the first is the best OPE candidate), commits
to the candidate with the best posterior mean, and fine-tunes it with the
rest exactly as explore-then-commit does (periodic checks, a final
evaluation, the LCB pick).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from o2o_select.core.errors import O2OError
from o2o_select.core.strategies.base import Action, Evaluate
from o2o_select.core.strategies.etc import ETCConfig, ExploreThenCommit
from o2o_select.core.strategies.tracked import _check_frac, _check_nonneg


@dataclass(frozen=True)
class AOPSConfig:
    """``explore_fraction`` of the budget on GP-UCB evaluations (``beta``), then commit."""

    explore_fraction: float = 0.25
    beta: float = 2.0
    check_every: int = 4
    lcb: float = 1.0

    def __post_init__(self) -> None:
        _check_frac("explore_fraction", self.explore_fraction)
        _check_nonneg("beta", self.beta)
        ETCConfig(check_every=self.check_every, lcb=self.lcb)  # same checks


def gp_posterior(
    features: np.ndarray, observed: list[int], y: list[float], seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and s.d. of every candidate's value given evaluations ``y`` of ``observed``.

    Features are standardised; the RBF length scale starts at the median
    pairwise distance.  With fewer than two distinct observed candidates the
    GP has nothing to fit: the mean is the observed mean, the s.d. 0 where
    observed and large elsewhere (so GP-UCB tries a new candidate next).
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    x = np.asarray(features, dtype=float)
    x = (x - x.mean(axis=0)) / np.where(x.std(axis=0) > 0, x.std(axis=0), 1.0)
    yv = np.asarray(y, dtype=float)
    if len(set(observed)) < 2 or np.ptp(yv) == 0:
        # Nothing to fit yet: the observed mean everywhere, certain where observed.
        sd = np.full(len(x), max(float(yv.std()), abs(float(yv.mean())), 1.0))
        sd[list(set(observed))] = 0.0
        return np.full(len(x), yv.mean()), sd
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    scale = float(np.median(d[d > 0])) if (d > 0).any() else 1.0
    kernel = ConstantKernel(1.0) * RBF(
        length_scale=scale, length_scale_bounds=(scale / 100, scale * 100)
    ) + WhiteKernel(0.1, noise_level_bounds=(1e-4, 10.0))
    gp = GaussianProcessRegressor(
        kernel=kernel, normalize_y=True, random_state=seed, n_restarts_optimizer=0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(x[observed], yv)
        mean, sd = gp.predict(x, return_std=True)
    return np.asarray(mean, dtype=float), np.asarray(sd, dtype=float)


class AOPS(ExploreThenCommit):
    """GP-guided evaluation of the pool (A-OPS), then commit and fine-tune."""

    name: ClassVar[str] = "aops"
    config_class: ClassVar[type | None] = AOPSConfig
    needs: ClassVar[tuple[str, ...]] = ("probe_actions",)

    def __init__(self, config: AOPSConfig | None = None) -> None:
        self.aops = config or AOPSConfig()
        super().__init__(
            ETCConfig(
                shortlist=0,
                explore_fraction=self.aops.explore_fraction,
                check_every=self.aops.check_every,
                lcb=self.aops.lcb,
            )
        )

    def _start(self) -> None:
        missing = [c.name for c in self.p.candidates if c.probe_actions is None]
        if missing:
            raise O2OError(
                f"strategy 'aops' needs each candidate's probe_actions (greedy actions on "
                f"dataset states); missing for {', '.join(missing[:3])}"
                + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
            )
        widths = {len(c.probe_actions or ()) for c in self.p.candidates}
        if len(widths) != 1:
            raise O2OError(f"strategy 'aops': probe_actions of different lengths {sorted(widths)}")
        super()._start()
        self.features = np.array([c.probe_actions for c in self.p.candidates], dtype=float)
        explore = min(
            int(self.aops.explore_fraction * self.p.budget),
            self.p.budget - self.p.finetune_steps - self.p.eval_steps,
        )
        self.n_evals = max(1, explore // self.p.eval_steps)
        self.todo = []  # the explore phase is GP-driven, not a fixed list

    def _gp(self) -> tuple[np.ndarray, np.ndarray]:
        seen = [o for o in self.obs if o.checkpoint == 0 and o.source == "eval"]
        return gp_posterior(self.features, [o.candidate for o in seen], [o.estimate for o in seen])

    def _next(self, remaining: int) -> Action | None:
        if self.committed is None:
            done = sum(1 for o in self.obs if o.source == "eval")
            affordable = remaining - self.p.eval_steps >= self.p.finetune_steps + self.p.eval_steps
            if done < self.n_evals and affordable:
                if done == 0:
                    return Evaluate(self.ope_order()[0])
                mean, sd = self._gp()
                order = self.ope_order()
                ucb = mean + self.aops.beta * sd
                return Evaluate(max(order, key=lambda i: (ucb[i], -order.index(i))))
            if done:
                mean, _ = self._gp()
                order = self.ope_order()
                self.committed = max(order, key=lambda i: (mean[i], -order.index(i)))
        return super()._next(remaining)


__all__ = ["AOPS", "AOPSConfig", "gp_posterior"]
