"""The candidate pool: specs, pool files, building and offline pretraining.

One module per idea; this package re-exports their public names, so
``from o2o_select.rl.pool import ...`` keeps working:

* :mod:`~o2o_select.rl.pool.registry` -- the usable d3rlpy algorithms and their defaults;
* :mod:`~o2o_select.rl.pool.overrides` -- overrides checked and turned into a d3rlpy config;
* :mod:`~o2o_select.rl.pool.spec` -- :class:`CandidateSpec`, its validation and the paper's grid;
* :mod:`~o2o_select.rl.pool.build` -- a spec's config and algorithm with networks built;
* :mod:`~o2o_select.rl.pool.files` -- pool files (JSON / TOML);
* :mod:`~o2o_select.rl.pool.checkpoints` -- ``.d3`` files with sha256 and the safe format;
* :mod:`~o2o_select.rl.pool.layout` -- checkpoint file names in a candidates folder;
* :mod:`~o2o_select.rl.pool.training` -- :func:`pretrain`, idempotent, of picklable arguments;
* :mod:`~o2o_select.rl.pool.progress` -- progress bars and status lines.
"""

from o2o_select.rl.pool.build import (
    ActionBounds,
    build_algo,
    env_action_bounds,
    hparams,
    spec_config,
)
from o2o_select.rl.pool.checkpoints import (
    SAFE_FORMAT,
    atomic_save_algo,
    load_d3,
    load_policy,
    load_safe,
    safe_paths,
    save_safe,
)
from o2o_select.rl.pool.files import load_pool_file, save_pool_file
from o2o_select.rl.pool.layout import (
    META,
    PRETRAINED,
    PRETRAINED_FILES,
    CandidateFiles,
    CheckpointLayout,
    candidate_dir,
)
from o2o_select.rl.pool.overrides import MAX_HIDDEN, MAX_INT_SETTING, SHORTHANDS
from o2o_select.rl.pool.progress import StatusLine, progress_bar
from o2o_select.rl.pool.registry import (
    PAPER_ALGOS,
    config_fields,
    learning_rate_fields,
    quiet_d3rlpy,
    resolve_algo,
)
from o2o_select.rl.pool.spec import CandidateSpec, default_grid, validate_spec
from o2o_select.rl.pool.training import (
    PretrainResult,
    dataset_fingerprint,
    fit_exactly,
    load_dataset_arg,
    pretrain,
)

__all__ = [
    "MAX_HIDDEN",
    "MAX_INT_SETTING",
    "META",
    "PAPER_ALGOS",
    "PRETRAINED",
    "PRETRAINED_FILES",
    "SAFE_FORMAT",
    "SHORTHANDS",
    "ActionBounds",
    "CandidateFiles",
    "CandidateSpec",
    "CheckpointLayout",
    "PretrainResult",
    "StatusLine",
    "atomic_save_algo",
    "build_algo",
    "candidate_dir",
    "config_fields",
    "dataset_fingerprint",
    "default_grid",
    "env_action_bounds",
    "fit_exactly",
    "hparams",
    "learning_rate_fields",
    "load_d3",
    "load_dataset_arg",
    "load_pool_file",
    "load_policy",
    "load_safe",
    "pretrain",
    "progress_bar",
    "quiet_d3rlpy",
    "resolve_algo",
    "safe_paths",
    "save_pool_file",
    "save_safe",
    "spec_config",
    "validate_spec",
]
