"""``o2o experiment``: typed configs, content keys, markers, and configs/tiny.toml end to end."""

from __future__ import annotations

import gzip
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from o2o_select.cli import main
from o2o_select.core.errors import O2OError
from o2o_select.experiments import stages
from o2o_select.experiments.expconfig import (
    bank_key,
    config_from_dict,
    dataset_key,
    load_config,
    ope_stage_key,
    pool_key,
    sweep_key,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "tiny.toml"
O2O = [sys.executable, "-m", "o2o_select.cli"]


def _raw() -> dict[str, Any]:
    import tomllib

    return tomllib.loads(TINY.read_text())


def _bad(tmp_path: Path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(O2OError) as e:
        load_config(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p))
    return msg


# -- configs ---------------------------------------------------------------------------------
def test_shipped_configs_load() -> None:
    for name in ("tiny", "small", "small-v1", "paper"):
        cfg = load_config(ROOT / "configs" / f"{name}.toml")
        assert cfg.name == name
    small = load_config(ROOT / "configs" / "small.toml")
    assert len(small.suite.envs) * len(small.suite.kinds) == 16
    assert len(small.triples()) == 32  # suite v2: two seeds of every pair
    v1 = load_config(ROOT / "configs" / "small-v1.toml")
    assert len(v1.triples()) == 20 and (v1.pool.ope_key, v1.pool.ope_steps) == ("fqe", 3000)
    assert small.bank.iterations == 32
    # two budgets worth 8 and 16 iterations of fine-tune + evaluate (the paper's ratio)
    one = small.bank.finetune_steps + small.bank.nominal_eval_steps
    assert [b // one for b in small.replay.budgets] == [8, 16]
    paper = load_config(ROOT / "configs" / "paper.toml")
    assert paper.replay.budgets == (160_000, 320_000) and paper.bank.finetune_steps == 10_000
    assert paper.pool.pretrain_steps == 200_000 and paper.dataset.n_transitions == 1_000_000


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n[bank]\niterationz = 3\n',
            "[bank] iterationz: unknown key",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n[bank]\niterations = -3\n',
            "[bank] iterations: must be a positive integer, got -3",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n[bank]\nexplore_std = "a"\n',
            "[bank] explore_std: must be a number",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\nkinds = ["medium", "expertish"]\n',
            "[suite] kinds: unknown kind 'expertish'",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n'
            '[replay]\nstrategies = ["ours", "magic"]\n',
            "[replay] strategies: unknown strategy 'magic'",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n[pool]\nalgos = ["SAC"]\n',
            "[pool] algos: unknown algorithm 'SAC'",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n'
            '[[suite.extra]]\npairs = ["Hopper:medium"]\nseeds = [1]\n',
            "[suite.extra] pairs: 'Hopper:medium' is not an ENV:KIND",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n'
            "[bank]\niterations = 4\nfinetune_steps = 100\n"
            "[replay]\nbudgets = [200, 800]\n",
            "[replay] budgets: 800 needs 8 fine-tuning iterations",
        ),
        (
            'name = "x"\n[suite]\nenvs = ["Pendulum-v1"]\n'
            "[bank]\nfinetune_steps = 100\n[replay]\nbudgets = [150]\n",
            "cannot pay one iteration",
        ),
        ('name = "x"\n[sweet]\nenvs = ["Pendulum-v1"]\n', "unknown table or key 'sweet'"),
        (
            'name = "x"\n[suite]\nenvs = "Pendulum-v1"\n',
            "[suite] envs: must be a non-empty list of strings",
        ),
        ('name = "x"\n[suite\n', "not valid TOML"),
        # issue 22.14: a name is the folder runs/<name>; it used to write outside runs/
        ('name = "../../x"\n[suite]\nenvs = ["Pendulum-v1"]\n', "name must be a folder name"),
        ('name = "/tmp/x"\n[suite]\nenvs = ["Pendulum-v1"]\n', "name must be a folder name"),
        ('name = ".."\n[suite]\nenvs = ["Pendulum-v1"]\n', "name must be a folder name"),
        ('name = "a\\\\b"\n[suite]\nenvs = ["Pendulum-v1"]\n', "name must be a folder name"),
        ('name = "x\\u001b[31m"\n[suite]\nenvs = ["Pendulum-v1"]\n', "name must be a folder"),
    ],
)
def test_bad_config_is_one_line_naming_the_key(tmp_path: Path, text: str, fragment: str) -> None:
    assert fragment in _bad(tmp_path, text)


def test_cli_refuses_bad_config_and_env_before_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\n[suite]\nenvs = ["NoSuchEnv-v9"]\n[bank]\niterations = 32\n')
    assert main(["experiment", str(p), "--out", str(tmp_path / "o"), "--plan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NoSuchEnv-v9" in err[0]
    assert main(["experiment", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["experiment", str(TINY), "--only", "Pendulum-v1:expert"]) == 2
    assert "no such pair" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# -- keys --------------------------------------------------------------------------------------
def test_keys_follow_the_config_slice_that_determines_each_stage() -> None:
    cfg = config_from_dict(_raw(), "tiny")
    env, kind = "Pendulum-v1", "medium"
    d, o, b = dataset_key(cfg, env, 0), pool_key(cfg, env, kind, 0), bank_key(cfg, env, kind, 0)
    more_replay = replace(cfg, replay=replace(cfg.replay, seeds=7, strategies=("ours", "oe")))
    assert (dataset_key(more_replay, env, 0), bank_key(more_replay, env, kind, 0)) == (d, b)
    ft = replace(cfg, bank=replace(cfg.bank, finetune_steps=40))
    assert pool_key(ft, env, kind, 0) == o and bank_key(ft, env, kind, 0) != b
    pool = replace(cfg, pool=replace(cfg.pool, pretrain_steps=70))
    assert dataset_key(pool, env, 0) == d and pool_key(pool, env, kind, 0) != o
    ds = replace(cfg, dataset=replace(cfg.dataset, sac_steps=1200))
    assert dataset_key(ds, env, 0) != d and bank_key(ds, env, kind, 0) != b
    assert dataset_key(cfg, env, 1) != d and pool_key(cfg, env, "random", 0) != o
    # A gate refuses or lets a dataset through unchanged: not part of any key.
    gated = replace(cfg, dataset=replace(cfg.dataset, medium_range=(0.2, 0.7)))
    assert (dataset_key(gated, env, 0), bank_key(gated, env, kind, 0)) == (d, b)
    # A setting left at its default is not part of the key: spelling it out changes nothing.
    raw = _raw()
    raw["bank"]["explore_std"] = 0.1
    assert bank_key(config_from_dict(raw, "tiny"), env, kind, 0) == b


def test_ope_is_its_own_stage() -> None:
    """A new OPE setting re-estimates OPE and re-assembles; pool and sweep keys stay."""
    cfg = config_from_dict(_raw(), "tiny")
    env, kind = "Pendulum-v1", "medium"
    keys = (pool_key, sweep_key, ope_stage_key, bank_key)
    before = [k(cfg, env, kind, 0) for k in keys]
    for change in ({"ope_steps": 77}, {"fqe_hidden": (8,)}):
        new = replace(cfg, pool=replace(cfg.pool, **change))
        after = [k(new, env, kind, 0) for k in keys]
        assert after[:2] == before[:2] and after[2] != before[2] and after[3] != before[3]
    # The ranking estimate changes the bank, not the OPE stage.
    rk = replace(cfg, pool=replace(cfg.pool, ope_key="critic"))
    after = [k(rk, env, kind, 0) for k in keys]
    assert after[:3] == before[:3] and after[3] != before[3]
    # The pretrained pool's own settings change every key below them.
    pt = replace(cfg, pool=replace(cfg.pool, pretrain_steps=70))
    assert all(k(pt, env, kind, 0) != v for k, v in zip(keys, before, strict=True))


def test_a_v1_bank_proves_its_curves_by_its_recorded_config() -> None:
    """A bank of the ``bank/1`` keys is matched by the sweep its own config implies."""
    from o2o_select.experiments.expconfig import curves_key, legacy_bank_key

    cfg = config_from_dict(_raw(), "tiny")
    env, kind = "Pendulum-v1", "medium"
    doc = {
        "provenance": {
            "config": cfg.to_dict(),
            "stage_keys": {"bank": legacy_bank_key(cfg, env, kind, 0)},
        }
    }
    assert curves_key(doc, env, kind, 0) == sweep_key(cfg, env, kind, 0)
    # Another OPE in the recorded config: the same curves.
    other = replace(cfg, pool=replace(cfg.pool, ope_steps=77))
    doc2 = {
        "provenance": {
            "config": other.to_dict(),
            "stage_keys": {"bank": legacy_bank_key(other, env, kind, 0)},
        }
    }
    assert curves_key(doc2, env, kind, 0) == sweep_key(cfg, env, kind, 0)
    # A key that its recorded config does not give proves nothing.
    doc["provenance"]["stage_keys"]["bank"] = "0" * 64
    assert curves_key(doc, env, kind, 0) is None
    assert curves_key({}, env, kind, 0) is None


def test_the_results_page_says_which_ope_each_bank_ranks_by(tmp_path: Path) -> None:
    from o2o_select.core.bank import write_bank
    from o2o_select.core.synth import synth_bank
    from o2o_select.experiments.expconfig import legacy_bank_key
    from o2o_select.experiments.results_page import ope_status_lines
    from o2o_select.experiments.stages import Pair

    cfg = config_from_dict(_raw(), "tiny")
    env, kind = "Pendulum-v1", "medium"
    new, old = Pair(env, kind, 0), Pair(env, kind, 1)
    files = {}
    for p in (new, old):
        b = synth_bank(n_candidates=2, n_checkpoints=2, episodes_per_checkpoint=2, seed=p.seed)
        if p is new:
            keys = {"ope": ope_stage_key(cfg, env, kind, 0), "bank": bank_key(cfg, env, kind, 0)}
            conf = {"n_out_of_range": 1, "p_top_stable": 0.75, "candidates": [{}, {}]}
        else:
            keys, conf = {"bank": legacy_bank_key(cfg, env, kind, 1)}, None
        b.extra["provenance"] = {"config": cfg.to_dict(), "stage_keys": keys,
                                 "ope_confidence": conf}  # fmt: skip
        files[p] = write_bank(b, tmp_path / f"{p.label}.json.gz")
    lines = "\n".join(ope_status_lines(cfg, files))
    assert "1 of 2 banks rank their candidates by this config's OPE" in lines
    row_new = next(ln for ln in lines.splitlines() if ln.startswith(f"| {new.label} "))
    row_old = next(ln for ln in lines.splitlines() if ln.startswith(f"| {old.label} "))
    assert "(this config)" in row_new and "1 of 2" in row_new and "75%" in row_new
    assert "(this config)" not in row_old and "no report" in row_old and "not kept" in row_old


def test_marker_detects_truncated_or_edited_output(tmp_path: Path) -> None:
    (tmp_path / "a.bin").write_bytes(b"x" * 100)
    stages.write_marker(tmp_path, "k1", ["a.bin"], {"n": 1})
    assert stages.read_marker(tmp_path, "k1") == {"n": 1}
    assert stages.read_marker(tmp_path, "k2") is None  # another key proves nothing
    (tmp_path / "a.bin").write_bytes(b"x" * 50)
    assert stages.read_marker(tmp_path, "k1") is None
    stages.marker_path(tmp_path).write_text("{trunc")
    assert stages.read_marker(tmp_path, "k1") is None


# -- end to end -----------------------------------------------------------------------------------
def _run(args: list[str], timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*O2O, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


# The kill-and-resume tests build one of tiny.toml's two pairs (its 8 candidates still give a
# mid-stage point to kill at) and compare it with that pair's bank from the full build.
ONE_PAIR = ["--only", "Pendulum-v1:random:0"]


def _one_pair(values: dict[str, Any]) -> dict[str, Any]:
    picked = {k: v for k, v in values.items() if k == "Pendulum-v1-random-s0.json.gz"}
    if len(picked) != 1:
        raise KeyError(f"the full build has no Pendulum-v1-random-s0 bank: {sorted(values)}")
    return picked


def _bank_values(folder: Path) -> dict[str, Any]:
    """Every bank's candidates (names, OPE, episodes, probes) without provenance."""
    out = {}
    for p in sorted((folder / "report" / "banks").glob("*.json.gz")):
        d = json.loads(gzip.decompress(p.read_bytes()))
        out[p.name] = {
            "candidates": d["candidates"],
            "probe_states": d["probe_states"],
            "behavior_value": d["behavior_value"],
            "random_value": d["random_value"],
        }
    return out


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """configs/tiny.toml built once, in-process (the reference for the other runs)."""
    pytest.importorskip("d3rlpy")
    out = tmp_path_factory.mktemp("tiny") / "exp"
    r = _run(["experiment", str(TINY), "--out", str(out), "--workers", "1", "-q"])
    assert r.returncode == 0, r.stderr[-3000:]
    yield out


@pytest.mark.slow
def test_tiny_experiment_end_to_end(tiny_run: Path, check_banks) -> None:
    rep = tiny_run / "report"
    banks = sorted((rep / "banks").glob("*.json.gz"))
    assert [b.name for b in banks] == [
        "Pendulum-v1-medium-s0.json.gz",
        "Pendulum-v1-random-s0.json.gz",
    ]
    for budget in ("100", "150"):
        check_banks(banks, budget=budget)
    d = json.loads(gzip.decompress(banks[0].read_bytes()))
    assert len(d["candidates"]) == 8 and len(d["probe_states"]) == 16
    assert all(
        len(c["checkpoints"]) == 4 and len(c["probe_actions"]) == 16 for c in d["candidates"]
    )
    assert all("train" in p for c in d["candidates"] for p in c["checkpoints"][1:])
    assert all(
        max(p["lengths"]) <= 50 for c in d["candidates"] for p in c["checkpoints"]
    )  # time limit
    assert d["provenance"]["stage_keys"]["bank"] == bank_key(
        load_config(TINY), "Pendulum-v1", "medium", 0
    )
    page = (rep / "results.md").read_text()
    assert "## Budget 100" in page and "| Pendulum-v1 | medium |" in page and "## The banks" in page
    # How well each estimate the banks carry ranks, with the one they rank by marked.
    assert "### How well each off-policy estimate ranks" in page
    assert "| `fqe-bounded` | 2 | 2 |" in page and "`critic`" in page
    for f in ("table-100.md", "table-150.tex", "figures/Pendulum-v1-medium-s0.png"):
        assert (rep / f).is_file()
    # Every stage task recorded what it cost, and the page sums it with none untimed.
    markers = set(tiny_run.glob("**/*.done.json"))  # pathlib's * matches dot-files
    assert len(markers) == 1 + 2 * (8 + 8 + 8 + 1)  # datasets; per pair pretrain, OPE, sweep, bank
    for m in markers:
        info = json.loads(m.read_text())["info"]
        assert info["cpu_s"] > 0 and info["wall_s"] > 0, m
    assert "## Compute" in page and "untimed)" not in page and "51 timed tasks of 51." in page
    # Everything is reused: the plan has nothing to run, and a rerun rebuilds nothing.
    r = _run(["experiment", str(TINY), "--out", str(tiny_run), "--plan"])
    assert r.returncode == 0, r.stderr
    total = [ln for ln in r.stdout.splitlines() if ln.startswith("total")][0].split()
    assert total[2] == "0", r.stdout
    assert "measured: the 51 finished tasks that recorded their CPU time" in r.stdout, r.stdout
    assert "calibrated:" not in r.stdout  # nothing left to run


@pytest.mark.slow
def test_a_report_outlives_its_run_folder(tiny_run: Path, tmp_path: Path) -> None:
    """A report remade from an empty run folder keeps its banks, tables and CPU hours."""
    import shutil

    from o2o_select.experiments.pipeline import select_pairs
    from o2o_select.experiments.results_page import write_report

    cfg = load_config(TINY)
    rep = tmp_path / "rep"
    shutil.copytree(tiny_run / "report", rep)
    assert (rep / "compute.json").is_file() and (rep / "replays.json.gz").is_file()
    before = (rep / "results.md").read_text()
    write_report(cfg, tmp_path / "empty", select_pairs(cfg, None), rep)
    after = (rep / "results.md").read_text()
    assert "2 of these banks are not in this run folder" in after
    for name in ("table-100.md", "table-150.md"):
        assert (rep / name).read_text() == (tiny_run / "report" / name).read_text()
    compute = before[before.index("## Compute") :].splitlines()
    assert [ln for ln in compute if ln.startswith("| Pendulum")] == [
        ln for ln in after[after.index("## Compute") :].splitlines() if ln.startswith("| Pendulum")
    ]
    assert "51 timed tasks of 51." in after
    assert "2 of 2 banks rank their candidates by this config's OPE" in after
    # A copy built with other bank settings is not this config's bank: it is left out.
    f = rep / "banks" / "Pendulum-v1-random-s0.json.gz"
    d = json.loads(gzip.decompress(f.read_bytes()))
    d["provenance"]["stage_keys"]["bank"] = "0" * 64
    d["provenance"]["stage_keys"]["sweep"] = "0" * 64
    f.write_bytes(gzip.compress(json.dumps(d).encode()))
    write_report(cfg, tmp_path / "empty", select_pairs(cfg, None), rep)
    page = (rep / "results.md").read_text()
    assert page.count("| Pendulum-v1-random-s0 |") == 0 and "1 of 2" in page


@pytest.mark.slow
def test_new_replay_setting_reruns_only_replay_and_corrupt_bank_is_rebuilt(
    tiny_run: Path, tmp_path: Path
) -> None:
    raw = TINY.read_text().replace("seeds = 2\n", "seeds = 3\n")
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(raw)
    before = {p: p.stat().st_mtime_ns for p in (tiny_run / "banks").rglob("bank.json.gz")}
    r = _run(
        ["experiment", str(cfg), "--out", str(tiny_run), "--report", str(tmp_path / "rep"), "-q"]
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert "over 3 replay seeds" in (tmp_path / "rep" / "results.md").read_text()
    # Truncate one bank: its marker no longer proves it, only the assembly reruns.
    bank = next(iter(before))
    good = bank.read_bytes()
    bank.write_bytes(good[: len(good) // 2])
    r = _run(["experiment", str(cfg), "--out", str(tiny_run), "--plan"])
    plan = {ln.split()[0]: ln.split() for ln in r.stdout.splitlines()[2:]}
    assert plan["assemble"][2] == "1" and plan["sweep"][2] == "0" and plan["pretrain"][2] == "0", (
        r.stdout
    )
    assert "calibrated: " in r.stdout, r.stdout  # the rest, scaled by what the tasks took
    r = _run(
        ["experiment", str(cfg), "--out", str(tiny_run), "--report", str(tmp_path / "rep"), "-q"]
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (
        json.loads(gzip.decompress(bank.read_bytes()))["candidates"]
        == json.loads(gzip.decompress(good))["candidates"]
    )


@pytest.mark.slow
def test_killed_experiment_resumes_to_the_same_banks(tiny_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    # One pair of the two: every stage still runs (and is killed inside the sweep), at half cost.
    cmd = [*O2O, "experiment", str(TINY), "--out", str(out), "--workers", "1", "-q", *ONE_PAIR]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    # Kill once the sweep has recorded some checkpoints (mid-stage), not at a stage boundary.
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list(out.glob("banks/*/records/*.json"))) >= 3:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not list(out.glob("banks/*/bank.json.gz"))
    r = _run(["experiment", str(TINY), "--out", str(out), "--workers", "1", "-q", *ONE_PAIR])
    assert r.returncode == 0, r.stderr[-2000:]
    assert _bank_values(out) == _one_pair(_bank_values(tiny_run))


# -- two-node Ray -------------------------------------------------------------------------------
def _procs() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process (Linux /proc)."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        out[int(d.name)] = (ppid, cmd)
    return out


def _tree(roots: set[int]) -> set[int]:
    procs = _procs()
    found = set(r for r in roots if r in procs)
    grew = True
    while grew:
        kids = {p for p, (pp, _) in procs.items() if pp in found} - found
        found |= kids
        grew = bool(kids)
    return found


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_two_node_ray_cluster_survives_a_lost_node(tiny_run: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    ray_bin = str(Path(sys.executable).with_name("ray"))
    temp = Path("/tmp") / f"o2o-ray-{os.getpid()}"  # short: Ray's socket paths have a length limit
    port = _free_port()
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    ours: set[int] = set()

    def start(args: list[str]) -> set[int]:
        before = set(_procs())
        subprocess.run(
            [ray_bin, "start", *args, "--num-cpus", "1", "--disable-usage-stats"],
            check=True,
            capture_output=True,
            timeout=120,
            env=env,
        )
        return {p for p, (_, cmd) in _procs().items() if p not in before and str(temp) in cmd}

    try:
        ours |= start(
            [
                "--head",
                "--node-ip-address",
                "127.0.0.1",
                "--port",
                str(port),
                "--temp-dir",
                str(temp),
                "--include-dashboard",
                "false",
            ]
        )
        second = start(["--address", f"127.0.0.1:{port}", "--node-ip-address", "127.0.0.1"])
        ours |= second
        raylet = [p for p in second if "raylet" in _procs().get(p, (0, ""))[1].split(" ")[0]]
        assert len(raylet) == 1, second
        out = tmp_path / "exp"
        # Stages are content-keyed: the dataset is taken over from the reference build, so the
        # cluster spends its time on the stages a node is lost in (pretraining, OPE, sweep).
        shutil.copytree(tiny_run / "datasets", out / "datasets")
        proc = subprocess.Popen(
            [
                *O2O,
                "experiment",
                str(TINY),
                "--out",
                str(out),
                "--ray-address",
                f"127.0.0.1:{port}",
                "-q",
                *ONE_PAIR,
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list(out.glob("offline/*/candidates/*/.pretrain.done.json"))) >= 4:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before the node could be killed"
        ours |= _tree(set(raylet))
        os.kill(raylet[0], signal.SIGKILL)  # the second node is gone, with its workers
        _, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, err[-3000:]
        assert _bank_values(out) == _one_pair(_bank_values(tiny_run))
    finally:
        # Stop exactly what we started (`ray stop` would end every Ray on the machine).
        for p in _tree(ours | {p for p, (_, cmd) in _procs().items() if str(temp) in cmd}):
            try:
                os.kill(p, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def test_per_env_dataset_overrides_change_only_that_env(tmp_path: Path) -> None:
    base = load_config(ROOT / "configs" / "small.toml")
    raw = (ROOT / "configs" / "small.toml").read_text()
    assert base.dataset_for("AntBulletEnv-v0").sac_steps == 200_000
    assert base.dataset_for("HopperBulletEnv-v0").sac_steps == 50_000
    assert base.dataset_for("AntBulletEnv-v0").max_episode_steps == 250  # shared
    plain = tmp_path / "plain.toml"
    plain.write_text(
        raw.replace(
            '\n[dataset.env."AntBulletEnv-v0"]\nsac_steps = 200000\nsnapshots = 100\n', "\n"
        )
    )
    other = load_config(plain)
    assert dataset_key(other, "HopperBulletEnv-v0", 0) == dataset_key(base, "HopperBulletEnv-v0", 0)
    assert dataset_key(other, "AntBulletEnv-v0", 0) != dataset_key(base, "AntBulletEnv-v0", 0)
    assert '[dataset.env."AntBulletEnv-v0"] max_episode_steps: the time limit is shared' in _bad(
        tmp_path, raw.replace("snapshots = 100\n", "snapshots = 100\nmax_episode_steps = 100\n", 1)
    )
    assert "is not one of [suite] envs" in _bad(
        tmp_path,
        raw.replace('[dataset.env."AntBulletEnv-v0"]\nsac', '[dataset.env."Nope-v0"]\nsac'),
    )


@pytest.mark.slow
def test_keep_copies_the_pools_the_banks_were_made_from(
    tiny_run: Path, tmp_path: Path, check_banks
) -> None:
    from o2o_select.experiments.attach import probe_mismatch
    from o2o_select.experiments.keep import load_kept

    args = ["--report-only", "--report", str(tmp_path / "rep"), "--keep", str(tmp_path / "kept")]
    r = _run(["experiment", str(TINY), "--out", str(tiny_run), *args, "-q"])
    assert r.returncode == 0, r.stderr[-3000:]
    for bank in sorted((tiny_run / "report" / "banks").glob("*.json.gz")):
        kept = load_kept(tmp_path / "kept" / bank.name.removesuffix(".json.gz"))
        doc = json.loads(gzip.decompress(bank.read_bytes()))
        assert [c.name for c in kept.candidates] == [c["name"] for c in doc["candidates"]]
        assert kept.pool_key == doc["provenance"]["stage_keys"]["pool"]
        # the kept networks act exactly as the pretrained candidates the bank probed
        assert probe_mismatch(doc, [c.weights for c in kept.candidates]) == 0.0
    # a new OPE attached from the kept pool, without the run folder
    banks = sorted((tiny_run / "report" / "banks").glob("*.json.gz"))
    kept0, kept1 = (tmp_path / "kept" / b.name.removesuffix(".json.gz") for b in banks)
    new = tmp_path / "attached.json.gz"
    r = _run(["bank", "attach-ope", str(banks[0]), str(kept0), "--out", str(new),
              "--ope-steps", "20", "--fqe-hidden", "16", "--workers", "1", "-q"])  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    d = json.loads(gzip.decompress(new.read_bytes()))
    assert all(c["ope"] == c["estimates"]["fqe-bounded"] for c in d["candidates"])
    assert d["provenance"]["ope_attached"]["pool"]["probe_max_abs_diff"] == 0.0
    assert d["provenance"]["ope_confidence"]["top"] in {c["name"] for c in d["candidates"]}
    check_banks([new], budget=100)
    # another pair's pool is refused in one line, before any FQE
    r = _run(["bank", "attach-ope", str(banks[0]), str(kept1), "--out", str(tmp_path / "x.gz")])
    assert r.returncode != 0 and "not the pool" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.gz").exists()


def test_a_recorded_config_with_per_env_datasets_reads_back() -> None:
    """small.toml's [dataset.env."AntBulletEnv-v0"] survives to_dict -> config_from_record,
    so a v1 bank built from it proves its curves (the results page keeps it)."""
    from o2o_select.experiments.expconfig import (
        config_from_record,
        curves_key,
        legacy_bank_key,
        load_config,
        sweep_key,
    )

    cfg = load_config(ROOT / "configs" / "small.toml")
    rec = cfg.to_dict()
    assert "dataset_env" in rec
    back = config_from_record(json.loads(json.dumps(rec)))
    assert back.to_dict() == rec
    pair = ("AntBulletEnv-v0", "medium", 0)
    doc = {"provenance": {"config": rec, "stage_keys": {"bank": legacy_bank_key(cfg, *pair)}}}
    assert curves_key(doc, *pair) == sweep_key(cfg, *pair)
    # every committed v1 bank of the suite proves its curves against v1's config
    cfg = load_config(ROOT / "configs" / "small-v1.toml")
    banks = sorted((ROOT / "benchmarks" / "suite-small" / "banks").glob("*.json.gz"))
    assert len(banks) == 20
    for bank in banks:
        d = json.loads(gzip.decompress(bank.read_bytes()))
        key = curves_key(d, d["env"], d["dataset"], int(d["seed"]))
        assert key == sweep_key(cfg, d["env"], d["dataset"], int(d["seed"])), bank.name
