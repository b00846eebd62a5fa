"""Issue 22 (third reliability review): each defect reproduced at the CLI or unit level."""

from __future__ import annotations

import pytest

from o2o_select.cli import main


def _err(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def test_a_second_budget_value_is_a_usage_error_where_one_is_taken(tmp_path, capsys):
    """22.3: ``--budget 100 150`` silently used 150."""
    assert main(["run", "--budget", "100", "150", "--out", str(tmp_path / "r")]) == 2
    assert "got a second one (150)" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    bank = tmp_path / "b.json"
    assert main(["bank", "synth", "-o", str(bank), "--candidates", "2", "--checkpoints", "4"]) == 0
    capsys.readouterr()
    assert main(["bank", "validate", str(bank), "--budget", "100", "150"]) == 2
    assert _err(capsys) == ["error: --budget takes one value here; got a second one (150)"]
    # where several budgets are meant, they still are
    assert main(["replay", str(bank), "--budget", "20", "40", "--strategies", "oe"]) == 0
    assert capsys.readouterr().out.count("budget") >= 2


def test_a_gzip_bomb_bank_is_refused_in_one_line(tmp_path, capsys):
    """22.4: 70 MiB of JSON whitespace in a 70 KB .json.gz was decompressed whole."""
    import gzip

    bomb = tmp_path / "bomb.json.gz"
    bomb.write_bytes(gzip.compress(b" " * (70 << 20), compresslevel=9))
    assert bomb.stat().st_size < 200_000
    rc = main(["bank", "validate", str(bomb)])
    err = _err(capsys)
    assert rc in (1, 2) and len(err) == 1 and "expands to more than 64 MiB" in err[0], err


def _synth(path, *extra: str) -> None:
    args = ["bank", "synth", "-o", str(path), "--candidates", "3", "--checkpoints", "6"]
    assert main([*args, "--episodes", "2", *extra]) == 0


def test_bank_names_are_escaped_in_tables_and_on_the_terminal(tmp_path, capsys):
    """22.15: names went raw into LaTeX (``\\input`` survived), markdown (``|``) and bank info."""
    import json

    bank = tmp_path / "b.json"
    _synth(bank)
    d = json.loads(bank.read_text())
    d["env"] = r"\input{/etc/passwd}|x"
    d["dataset"] = "d|s\x1b[2J\nnext"
    d["candidates"][0]["name"] = "c\x1b[31mred\x07"
    bank.write_text(json.dumps(d))
    capsys.readouterr()

    assert main(["bank", "info", str(bank)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out
    assert "c\\x1b[31mred\\x07" in out and "d|s\\x1b[2J\\x0anext" in out

    fast = ["-b", "30000", "-s", "1", "--strategies", "ope", "oe", "ft"]
    assert main(["replay", str(bank), *fast, "--format", "latex"]) == 0
    tex = capsys.readouterr().out
    assert r"\input{" not in tex and r"\textbackslash{}input\{/etc/passwd\}\textbar{}x" in tex
    assert "\x1b" not in tex and "\\x1b" not in tex.replace(r"\textbackslash{}x1b", "")

    assert main(["replay", str(bank), *fast]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("|")]
    widths = {ln.replace("\\|", "").count("|") for ln in rows}
    assert len(widths) == 1, rows  # every row has as many cells as the header
    assert any(r"\\input\{/etc/passwd\}\|x" in ln for ln in rows), rows


def test_an_error_line_shows_control_characters_escaped(tmp_path, capsys):
    """22.15: a path with a newline or an ANSI escape broke the one-line error."""
    bad = tmp_path / "no\x1b[2Jsuch\nbank.json"
    assert main(["bank", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\x1b" not in err and "no\\x1b[2Jsuch\\x0abank" in err


def test_compare_keys_banks_by_path_not_file_name(tmp_path, capsys):
    """22.16: two ``*/bank.json`` were refused with a misleading message."""
    import json

    for k, sub in enumerate(("a", "b")):
        (tmp_path / sub).mkdir()
        _synth(tmp_path / sub / "bank.json", "--seed", str(k))
    banks = [str(tmp_path / "a" / "bank.json"), str(tmp_path / "b" / "bank.json")]
    capsys.readouterr()
    opts = ["-b", "30000", "-s", "2", "--strategies", "ope", "oe", "ft", "--reps", "20"]
    assert main(["compare", *banks, *opts, "--out", str(tmp_path / "c")]) == 0, _err(capsys)
    doc = json.loads((tmp_path / "c" / "compare.json").read_text())
    assert doc["banks"] == ["a/bank.json", "b/bank.json"]
    records = tmp_path / "c" / "records.json"
    assert {r["bank"] for r in json.loads(records.read_text())} == set(doc["banks"])
    # the records read back with the same banks
    assert main(["compare", *banks, "--from-json", str(records), "--reps", "20",
                 "--out", str(tmp_path / "d")]) == 0, _err(capsys)  # fmt: skip
    # one file twice (under two spellings) is refused in one line
    twice = [banks[0], str(tmp_path / "a" / ".." / "a" / "bank.json")]
    capsys.readouterr()
    assert main(["compare", *twice, *opts, "--out", str(tmp_path / "e")]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "given twice" in err[0], err


def test_bank_labels_are_shortest_unique_suffixes(tmp_path):
    from o2o_select.experiments.compare import bank_labels

    paths = [tmp_path / "x" / "p" / "bank.json", tmp_path / "y" / "p" / "bank.json",
             tmp_path / "other.json"]  # fmt: skip
    assert list(bank_labels(paths).values()) == ["x/p/bank.json", "y/p/bank.json", "other.json"]


def test_huge_synth_banks_are_refused_before_any_allocation(tmp_path, capsys):
    """22.20: ``bank synth`` with huge sizes ended in an allocation traceback."""
    from o2o_select.core.errors import ConfigError
    from o2o_select.core.synth import MAX_SYNTH_EPISODES, synth_bank, synth_episodes

    out = tmp_path / "b.json"
    for opt, value in (("--candidates", "100000000"), ("--episodes", "10000000")):
        assert main(["bank", "synth", "-o", str(out), opt, value]) == 2
        err = _err(capsys)
        assert len(err) == 1 and opt in err[0] and "at most 2,000,000" in err[0], err
    assert not out.exists()
    with pytest.raises(ConfigError, match="n_candidates 10000 x n_checkpoints 33"):
        synth_bank(n_candidates=10_000)
    # the paper-sized default is far inside the bound
    assert synth_episodes(16, 33, 100) < MAX_SYNTH_EPISODES // 10


@pytest.mark.parametrize(
    "sizes, needle",
    [
        ((16384,) * 64, "at most 16 hidden layers, got 64"),
        ((16384,), "a layer has at most 4096 units, got 16384"),
        ((4096, 4096, 4096), "33,554,432 weights"),
        ((0, 8), "positive integers"),
        ((), "non-empty"),
    ],
)
def test_network_sizes_are_bounded_in_the_configs(sizes, needle):
    """22.20: pool networks 64 x 16384 and unbounded ``[pool] hidden_units``."""
    from o2o_select.core.checks import check_hidden_sizes
    from o2o_select.core.errors import ConfigError
    from o2o_select.experiments.expconfig import PoolConfig
    from o2o_select.rl.datasets import DatasetConfig

    with pytest.raises(ConfigError, match=needle):
        check_hidden_sizes(sizes, "x")
    from o2o_select.core.configio import from_table

    for key in ("hidden_units", "fqe_hidden"):  # [pool] keys: PoolSettings' check, named
        with pytest.raises(ConfigError, match=rf"^\[pool\] {key}: "):
            from_table(PoolConfig, {key: list(sizes)}, "pool")
    with pytest.raises(ConfigError, match=r"^sac_hidden: "):
        DatasetConfig(sac_hidden=sizes)
    from o2o_select.experiments.offline import OfflineConfig

    for key in ("hidden_units", "fqe_hidden", "sac_hidden"):  # --hidden, --fqe-hidden, ...
        with pytest.raises(ConfigError, match=rf"^{key}: "):
            OfflineConfig(env="Pendulum-v1", dataset="random", **{key: sizes})
    assert check_hidden_sizes((4096, 4096), "x") == (4096, 4096)  # two wide layers: allowed
    assert PoolConfig(hidden_units=(256, 256)).hidden_units == (256, 256)


def test_an_experiment_toml_with_huge_pool_networks_is_one_line(tmp_path, capsys):
    """22.20 at the CLI: ``experiment --plan`` names the field."""
    toml = tmp_path / "e.toml"
    toml.write_text(
        'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\nkinds = ["random"]\n'
        "[pool]\nhidden_units = [" + ", ".join(["16384"] * 64) + "]\n"
    )
    assert main(["experiment", str(toml), "--plan"]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "[pool] hidden_units: at most 16 hidden layers" in err[0], err


def test_plot_into_a_missing_folder_is_refused_as_other_file_outputs_are(tmp_path, capsys):
    """22.23: ``plot -o /nonexistent/dir/x.png`` made the folders silently."""
    bank = tmp_path / "b.json"
    _synth(bank)
    capsys.readouterr()
    for argv in (
        ["plot", str(bank), "-o", str(tmp_path / "no" / "dir" / "x.png")],
        ["bank", "synth", "-o", str(tmp_path / "no" / "dir" / "b.json")],
    ):
        assert main(argv) == 2
        err = _err(capsys)
        assert err == [f"error: --out {argv[-1]}: folder {tmp_path / 'no' / 'dir'} does not exist"]
    assert not (tmp_path / "no").exists()
    assert main(["plot", str(bank), "-o", str(tmp_path / "x.png")]) == 0
    assert (tmp_path / "x.png").is_file()


def test_complex_valued_observations_are_refused_in_one_line(tmp_path, capsys):
    """22.23: complex observations were cast to float with only a ComplexWarning."""
    import warnings

    import h5py
    import numpy as np

    p = tmp_path / "c.hdf5"
    n = 20
    with h5py.File(p, "w") as f:
        f["observations"] = np.ones((n, 3), dtype=np.complex64) * (1 + 2j)
        f["actions"] = np.zeros((n, 1), np.float32)
        f["rewards"] = np.zeros(n, np.float32)
        f["terminals"] = np.zeros(n, bool)
        f["timeouts"] = np.r_[np.zeros(n - 1, bool), True]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning either
        assert main(["dataset", "info", str(p)]) == 2
    err = _err(capsys)
    assert len(err) == 1 and "'observations' holds complex64 values" in err[0], err
