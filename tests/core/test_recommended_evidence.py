"""The `recommended` alias is the strategy the committed cross-validation evidence fitted."""

import json
from dataclasses import asdict
from pathlib import Path

import pytest

from o2o_select.core.strategies import RECOMMENDED, RECOMMENDED_CONFIG

CV = Path(__file__).resolve().parents[2] / "benchmarks/results/strategy-cv/cv.json"


def test_recommended_matches_the_committed_cv_fit():
    if not CV.is_file():
        pytest.fail(f"{CV} is missing: run bash benchmarks/strategy_cv.sh")
    fitted = json.loads(CV.read_text())["fitted"]["auto"]
    assert RECOMMENDED == fitted["strategy"]
    have = {} if RECOMMENDED_CONFIG is None else json.loads(json.dumps(asdict(RECOMMENDED_CONFIG)))
    assert have == fitted["config"]
