"""End-to-end `o2o run` at tiny sizes: real d3rlpy, real Pendulum-v1."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from o2o_select.cli import main

POOL = [
    {"name": "iql", "algo": "IQL", "hidden_units": [32, 32], "batch_size": 32},
    {"name": "rebrac", "algo": "ReBRAC", "hidden_units": [32, 32], "batch_size": 32},
]
TINY = [
    "--pretrain-steps",
    "40",
    "--ope-steps",
    "40",
    "--fqe-hidden",
    "32,32",
    "--finetune-steps",
    "200",
    "--eval-steps",
    "200",
    "--workers",
    "1",
    "--seed",
    "3",
]


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    p = tmp_path_factory.mktemp("pool") / "pool.json"
    p.write_text(json.dumps(POOL))
    return p


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A D4RL-format file: 1000 uniform-random Pendulum transitions."""
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    obs, act, rew, term, tout = [], [], [], [], []
    o, _ = env.reset(seed=0)
    for _ in range(1000):
        a = rng.uniform(-2, 2, size=1).astype(np.float32)
        o2, r, te, tr, _ = env.step(a)
        for lst, v in ((obs, o), (act, a), (rew, r), (term, te), (tout, tr)):
            lst.append(v)
        o = o2
        if te or tr:
            o, _ = env.reset()
    p = tmp_path_factory.mktemp("data") / "pendulum-random.hdf5"
    with h5py.File(p, "w") as f:
        for k, v in (
            ("observations", obs),
            ("actions", act),
            ("rewards", rew),
            ("terminals", term),
            ("timeouts", tout),
        ):
            f[k] = np.asarray(v)
    return p


def run_args(dataset, pool, out, budget=1200, strategy=("ours",)):
    args = [
        "run",
        "--env",
        "Pendulum-v1",
        "--dataset",
        str(dataset),
        "--budget",
        str(budget),
        "--pool",
        str(pool),
        "--out",
        str(out),
        *TINY,
    ]
    for s in strategy:
        args += ["--strategy", s]
    return args


@pytest.fixture(scope="module")
def finished(dataset, pool, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "r"
    assert main(run_args(dataset, pool, out, strategy=("ours", "oe", "ft"))) == 0
    return out


def test_report_and_policy(finished):
    import d3rlpy

    rep = json.loads((finished / "report.json").read_text())
    for k in ("env", "budget", "spent", "selected", "history", "config", "ope", "behavior_value"):
        assert k in rep
    assert rep["env"] == "Pendulum-v1" and rep["budget"] == 1200
    assert set(rep["selected"]) >= {"candidate", "checkpoint", "estimate"}
    assert len(rep["history"]) == 3  # 1200 / (200 + 200)
    for h in rep["history"]:
        assert set(h) >= {"candidate", "checkpoint", "estimate", "max_ucb", "spent"}
    assert [h["spent"] for h in rep["history"]] == [400, 800, 1200]
    for s, r in rep["strategies"].items():
        assert r["spent"] <= 1200
        # the ledger equals the environment steps actually taken
        assert sum(r["env_steps_this_session"].values()) == r["spent"], s
    assert rep["strategies"]["ft"]["selected"]["checkpoint"] == 6
    algo = d3rlpy.load_learnable(str(finished / "policy.d3"), device="cpu:0")
    assert algo.predict(np.zeros((1, 3), np.float32)).shape == (1, 1)
    assert (finished / "summary.md").read_text().startswith("# o2o run")
    assert (finished / "figures" / "ours-timeline.png").is_file()


def test_the_run_reports_how_far_to_trust_its_ope(finished):
    """The OPE confidence report: in the run folder, report.json, summary.md and the table."""
    from o2o_select.experiments.run_report import print_table

    rep = json.loads((finished / "report.json").read_text())
    conf = rep["ope_confidence"]
    assert conf == json.loads((finished / "ope-confidence.json").read_text())
    names = {o["candidate"] for o in rep["ope"]}
    assert {c["name"] for c in conf["candidates"]} == names and conf["top"] in names
    assert sum(c["p_top"] for c in conf["candidates"]) == pytest.approx(1.0)
    for c in conf["candidates"]:
        assert c["interval"][0] <= c["estimate"] <= c["interval"][1]
        assert c["in_range"] == (conf["bounds"][0] <= c["estimate"] <= conf["bounds"][1])
    # Pendulum's rewards are <= 0: no value above 0 is attainable.
    assert conf["bounds"][1] == 0.0
    summary = (finished / "summary.md").read_text()
    assert "## How far to trust the OPE ranking" in summary and conf["top"] in summary
    assert print_table(rep).splitlines()[-1].startswith("OPE ranking: ")


def test_resume_of_finished_run_spends_nothing(finished, capsys):
    before = json.loads((finished / "report.json").read_text())
    assert main(["run", "--resume", str(finished)]) == 0
    after = json.loads((finished / "report.json").read_text())
    assert after["selected"] == before["selected"] and after["spent"] == before["spent"]
    for r in after["strategies"].values():
        assert sum(r["env_steps_this_session"].values()) == 0


def test_resume_with_other_config_is_refused(finished, capsys):
    assert main(["run", "--resume", str(finished), "--budget", "2400"]) == 2
    assert "budget" in capsys.readouterr().err


def test_existing_run_is_never_overwritten(finished, dataset, pool, capsys):
    mtime = (finished / "report.json").stat().st_mtime
    assert main(run_args(dataset, pool, finished)) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert (finished / "report.json").stat().st_mtime == mtime


def test_sigkill_mid_run_then_resume_within_budget(dataset, pool, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "o2o_select", *run_args(dataset, pool, out, budget=2000)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    journal = out / "online" / "ours" / "journal.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline:
        if journal.is_file() and len(journal.read_text().splitlines()) >= 5:
            break  # killed after a charge, before its outcome (or just after)
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    lines = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
    spent_before = sum(e["steps"] for e in lines if e["event"] == "charge")
    assert 0 < spent_before < 2000
    assert main(["run", "--resume", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    total = sum(
        json.loads(x)["steps"]
        for x in journal.read_text().splitlines()
        if json.loads(x)["event"] == "charge"
    )
    assert rep["spent"] == total <= 2000
    assert rep["spent"] >= spent_before


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (lambda a: a.__setitem__(a.index("--env") + 1, "NoSuchEnv-v9"), "unknown environment"),
        (lambda a: a.__setitem__(a.index("--env") + 1, "HopperBulletEnv-v0"), "shape"),
        (lambda a: a.__setitem__(a.index("--dataset") + 1, "/nonexistent/d.hdf5"), "d.hdf5"),
        (lambda a: a.__setitem__(a.index("--budget") + 1, "300"), "smaller than one iteration"),
    ],
)
def test_bad_input_writes_nothing(dataset, pool, tmp_path, capsys, mutate, needle):
    out = tmp_path / "bad"
    args = run_args(dataset, pool, out)
    mutate(args)
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error:") and needle in err[-1]
    assert not out.exists()


def test_bad_pool_and_nan_dataset(dataset, tmp_path, capsys):
    bad_pool = tmp_path / "pool.json"
    bad_pool.write_text(json.dumps([{"name": "x", "algo": "NoSuchAlgo"}]))
    assert main(run_args(dataset, bad_pool, tmp_path / "o1")) == 2
    assert "NoSuchAlgo" in capsys.readouterr().err
    nan = tmp_path / "nan.hdf5"
    with h5py.File(dataset) as src, h5py.File(nan, "w") as dst:
        for k in src:
            dst[k] = src[k][:]
        r = dst["rewards"][:]
        r[5] = np.nan
        dst["rewards"][...] = r
    good_pool = tmp_path / "good.json"
    good_pool.write_text(json.dumps(POOL))
    assert main(run_args(nan, good_pool, tmp_path / "o2")) == 2
    assert "rewards" in capsys.readouterr().err


def test_resume_on_a_folder_that_is_not_a_run(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    assert main(["run", "--resume", str(tmp_path / "x")]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_interrupted_then_resumed_equals_uninterrupted(
    dataset, pool, tmp_path, monkeypatch, capsys
):
    """Stopped between two actions (mid-iteration), a resumed run is the same run."""
    from o2o_select.core.journal import Journal

    ref = tmp_path / "ref"
    assert main(run_args(dataset, pool, ref, budget=2000)) == 0
    out = tmp_path / "cut"
    original = Journal.record_outcome

    def cut_after_five(self, seq, action, outcome):
        original(self, seq, action, outcome)
        if seq == 4:  # the 5th outcome: iteration 3's fine-tuning, before its evaluation
            raise KeyboardInterrupt

    monkeypatch.setattr(Journal, "record_outcome", cut_after_five)
    assert main(run_args(dataset, pool, out, budget=2000)) == 130
    assert f"continue with: o2o run --resume {out}" in capsys.readouterr().err
    monkeypatch.setattr(Journal, "record_outcome", original)
    assert main(["run", "--resume", str(out)]) == 0
    a = json.loads((ref / "report.json").read_text())
    b = json.loads((out / "report.json").read_text())
    assert b["selected"] == a["selected"] and b["spent"] == a["spent"] == 2000
    strip = lambda hs: [  # noqa: E731
        {k: h[k] for k in ("candidate", "checkpoint", "estimate", "max_ucb", "spent")} for h in hs
    ]
    assert strip(b["history"]) == strip(a["history"])
    assert b["strategies"]["ours"]["resumed_steps"] == 5


def test_live_ours_explore_monitors_with_exploration_episodes(dataset, pool, tmp_path):
    out = tmp_path / "x"
    assert main(run_args(dataset, pool, out, budget=1000, strategy=("ours-explore",))) == 0
    rep = json.loads((out / "report.json").read_text())
    hist = rep["history"]
    # 200-step Pendulum episodes: every 200-step fine-tuning iteration completes one
    assert len(hist) == 5 and {h["source"] for h in hist} == {"train"}
    assert (
        rep["spent"]
        == 1000
        == sum(rep["strategies"]["ours-explore"]["env_steps_this_session"].values())
    )
    assert rep["strategies"]["ours-explore"]["env_steps_this_session"]["evaluate"] == 0


def test_paper_bullet_env_runs_end_to_end(pool, tmp_path):
    """HopperBulletEnv-v0 (the paper's), a dataset the run makes itself, tiny sizes."""
    out = tmp_path / "hopper"
    args = [
        "run",
        "--env",
        "HopperBulletEnv-v0",
        "--dataset",
        "random",
        "--dataset-size",
        "600",
        "--budget",
        "800",
        "--pool",
        str(pool),
        "--out",
        str(out),
        *TINY,
    ]
    assert main(args) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["env"] == "HopperBulletEnv-v0" and rep["spent"] == 800
    assert rep["dataset"]["provenance"]["kind"] == "random"


def test_strategies_beyond_the_paper_run_live(dataset, pool, tmp_path):
    """Every new strategy on live d3rlpy candidates: within budget, a deployable pick; A-OPS
    gets probe actions computed from the pretrained policies."""
    out = tmp_path / "r"
    names = ("recommended", "etc", "cover", "halving", "rucbe", "aops", "ours-repaired")
    assert main(run_args(dataset, pool, out, strategy=names)) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["strategy"] == "recommended"
    for s in names:
        r = rep["strategies"][s]
        assert r["spent"] <= 1200 and (out / "online" / s / "policy.d3").is_file(), s
        assert r["selected"]["candidate"] in ("iql", "rebrac")


def test_killed_in_the_last_evaluation_resumes_to_a_report(finished, tmp_path, capsys):
    """Killed during the last affordable evaluation (its charge spent, no outcome):
    `--resume` finishes with a report instead of asking for an unaffordable evaluation."""
    import shutil

    out = tmp_path / "cut"
    shutil.copytree(finished, out)
    journal = out / "online" / "ours" / "journal.jsonl"
    lines = journal.read_text().splitlines()
    assert (
        json.loads(lines[-1])["event"] == "outcome" and json.loads(lines[-2])["event"] == "charge"
    )
    assert json.loads(lines[-2])["kind"] == "evaluate"
    journal.write_text("\n".join(lines[:-1]) + "\n")  # the last evaluation never completed
    (out / "report.json").unlink()
    assert main(["run", "--resume", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["spent"] == 1200
    assert sum(rep["strategies"]["ours"]["env_steps_this_session"].values()) == 0
    assert rep["history"][-1]["estimate"] is None and len(rep["history"]) == 3


def test_a_second_process_on_a_run_folder_is_refused(dataset, pool, tmp_path):
    """Two `o2o run` on one folder: the second (new run or --resume) is refused with one
    line naming the holder's pid; the first finishes with its journal intact."""
    out = tmp_path / "shared"
    cmd = [sys.executable, "-m", "o2o_select"]
    first = subprocess.Popen(
        [*cmd, *run_args(dataset, pool, out, budget=6000)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        journal = out / "online" / "ours" / "journal.jsonl"
        deadline = time.time() + 120
        while time.time() < deadline and not (journal.is_file() and journal.read_text().strip()):
            assert first.poll() is None, first.stderr.read()
            time.sleep(0.05)
        for second_args, needle in (
            (["run", "--resume", str(out)], f"in use by another o2o process (pid {first.pid})"),
            (run_args(dataset, pool, out, budget=6000), "already holds a run"),
        ):
            second = subprocess.run(
                [*cmd, *second_args], capture_output=True, text=True, timeout=120
            )
            err = second.stderr.strip().splitlines()
            assert second.returncode == 2, second.stderr
            assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], second.stderr
        assert first.wait(timeout=300) == 0, first.stderr.read()
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    lines = [json.loads(x) for x in journal.read_text().splitlines()]
    assert lines[0]["event"] == "header" and lines[0]["budget"] == 6000
    lines = lines[1:]
    assert [e["n"] for e in lines] == list(range(len(lines)))
    rep = json.loads((out / "report.json").read_text())
    assert rep["spent"] == sum(e["steps"] for e in lines if e["event"] == "charge") == 6000


def test_lock_is_reentrant_and_names_the_holder(tmp_path):
    from o2o_select.experiments.live_run import lock_run_dir, release_run_dir

    d = tmp_path / "r"
    d.mkdir()
    lock_run_dir(d)
    lock_run_dir(d)  # the same process may take it again
    code = (
        "import sys; from pathlib import Path; "
        "from o2o_select.experiments.live_run import lock_run_dir\n"
        "from o2o_select.core.errors import O2OError\n"
        "try:\n    lock_run_dir(Path(sys.argv[1]))\nexcept O2OError as e:\n    print(e)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(d)], capture_output=True, text=True, timeout=60
    )
    assert f"pid {os.getpid()}" in res.stdout
    release_run_dir(d)
    res = subprocess.run(
        [sys.executable, "-c", code, str(d)], capture_output=True, text=True, timeout=60
    )
    assert res.stdout == "" and res.returncode == 0


def _tampered(finished, tmp_path):
    import shutil

    out = tmp_path / "t"
    shutil.copytree(finished, out)
    return out


def _cheap_charges(events):
    hits = [e for e in events if e.get("event") == "charge" and e["kind"] == "finetune"][:2]
    assert len(hits) == 2
    for e in hits:
        e["steps"] = 1


def _big_estimate(events):
    e = next(e for e in events if e.get("event") == "outcome" and "estimate" in e["outcome"])
    e["outcome"]["estimate"] = 99999.0


def _edit_journal(d, strategy, fn, rechain):
    from o2o_select.core.journal import CHAIN_KEY, chain_hash

    path = d / "online" / strategy / "journal.jsonl"
    events = [json.loads(x) for x in path.read_text().splitlines()]
    fn(events)
    prev = ""
    for e in events:
        if rechain:
            e[CHAIN_KEY] = chain_hash(prev, e)
        prev = e[CHAIN_KEY]
    path.write_text("".join(json.dumps(e) + "\n" for e in events))


def _edit_json(path, fn):
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


@pytest.mark.parametrize(
    "tamper, needle",
    [
        (
            lambda d: (d / "online/ours/journal.jsonl").write_text(
                (d / "online/ours/journal.jsonl")
                .read_text()
                .replace('"steps": 200', '"steps": -200', 1)
            ),
            "does not match the chain hash",
        ),
        # issue 22.1: two FT charges edited from 200 to 1 used to buy a 6th iteration
        (
            lambda d: _edit_journal(d, "ft", _cheap_charges, rechain=False),
            "does not match the chain",
        ),
        (lambda d: _edit_journal(d, "ft", _cheap_charges, rechain=True), "which costs 200"),
        # issue 22.2: an edited OE estimate used to change the pick
        (
            lambda d: _edit_journal(d, "oe", _big_estimate, rechain=False),
            "does not match the chain",
        ),
        (
            lambda d: (d / "online/ours/journal.jsonl").write_text(
                "\n".join(
                    ln if k != 3 else '{"event": "outcome", "n": 2}'
                    for k, ln in enumerate(
                        (d / "online/ours/journal.jsonl").read_text().splitlines()
                    )
                )
                + "\n"
            ),
            "line 4",
        ),
        (lambda d: (d / "online/ours/journal.jsonl").unlink(), "its journal is missing"),
        (
            lambda d: _edit_json(
                d / "config.json", lambda c: c["online"].__setitem__("budget", 2400)
            ),
            "budget = 1200",
        ),
        (
            lambda d: _edit_json(d / "pool.json", lambda p: p[0].__setitem__("batch_size", 16)),
            "pool_sha256",
        ),
        (lambda d: (d / "pool.json").unlink(), "copy of its pool"),
    ],
)
def test_tampered_run_folder_refuses_resume_with_one_line(
    finished, tmp_path, capsys, tamper, needle
):
    out = _tampered(finished, tmp_path)
    tamper(out)
    capsys.readouterr()
    assert main(["run", "--resume", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and needle in err[0], err


def test_resume_needs_only_the_run_folder_not_the_dataset_file(
    finished, dataset, pool, tmp_path, capsys
):
    """22.24: a resume read the original --dataset (and --pool) file, though the folder holds D."""
    out = _tampered(finished, tmp_path)
    before = json.loads((out / "report.json").read_text())
    away = dataset.with_name(dataset.name + ".away")
    pool_away = pool.with_name(pool.name + ".away")
    dataset.rename(away)
    pool.rename(pool_away)
    try:
        capsys.readouterr()
        assert main(["run", "--resume", str(out)]) == 0, capsys.readouterr().err[-800:]
        after = json.loads((out / "report.json").read_text())
        for key in ("selected", "spent", "behavior_value", "random_value", "dataset", "ope"):
            assert after[key] == before[key], key
        # the held dataset is checked against its recorded sha256
        with open(out / "offline.d3buf", "ab") as f:
            f.write(b"\0")
        capsys.readouterr()
        assert main(["run", "--resume", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "offline.d3buf: sha256" in err[0], err
    finally:
        away.rename(dataset)
        pool_away.rename(pool)


def test_the_run_reads_its_own_copy_of_the_pool(finished):
    rep = json.loads((finished / "report.json").read_text())
    copy = json.loads((finished / "pool.json").read_text())
    assert copy == POOL and rep["config"]["offline"]["pool"] != str(finished / "pool.json")


def _swap(path, data):
    path.unlink()  # a new file, not a write through a hard link
    path.write_bytes(data)


def test_every_written_d3_has_its_sha256_next_to_it(finished):
    from o2o_select.core.fsutil import check_sha256

    d3s = sorted(finished.rglob("*.d3"))
    assert len(d3s) >= 6
    for p in d3s:
        assert check_sha256(p, required=True)


def test_swapped_or_unrecorded_d3_in_a_run_folder_is_refused(finished, tmp_path, capsys):
    rep = json.loads((finished / "report.json").read_text())
    sel = rep["selected"]
    for mutate, needle in (
        (lambda p: _swap(p, p.read_bytes()[:-1] + b"x"), "differs from the recorded"),
        (lambda p: p.with_name(p.name + ".sha256").unlink(), "no recorded sha256"),
    ):
        out = tmp_path / needle.replace(" ", "-")
        import shutil

        shutil.copytree(finished, out)
        ckpt = (
            out / "online" / "ours" / "candidates" / sel["candidate"] / f"ft_{sel['checkpoint']}.d3"
        )
        mutate(ckpt)
        capsys.readouterr()
        assert main(["run", "--resume", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("error:") and needle in err[-1], err
        assert (
            main(
                [
                    "export",
                    str(out),
                    "--candidate",
                    sel["candidate"],
                    "--checkpoint",
                    str(sel["checkpoint"]),
                    "--strategy",
                    "ours",
                    "-o",
                    str(out / "x.d3"),
                ]
            )
            == 2
        )
        assert needle in capsys.readouterr().err
        assert not (out / "x.d3").exists()


def test_a_d3_without_a_verified_sha256_needs_trust_pickle(finished, tmp_path, capsys):
    """Issue 22 (no pickle without consent): a .d3 from anywhere used to load with a warning."""
    import shutil

    p = tmp_path / "policy.d3"
    shutil.copyfile(finished / "policy.d3", p)
    args = ["evaluate", str(p), "--env", "Pendulum-v1", "--episodes", "1"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no recorded sha256" in err[0] and "--trust-pickle" in err[0], err
    assert main([*args, "--trust-pickle"]) == 0
    assert "warning:" in capsys.readouterr().err
    # the run folder's own files load (their sidecars verify) without the flag
    assert (
        main(["evaluate", str(finished / "policy.d3"), "--env", "Pendulum-v1", "--episodes", "1"])
        == 0
    )


def test_evaluate_on_an_env_of_another_shape_is_one_line(finished, capsys):
    """Issue 22.9: a policy evaluated on an env with another observation shape: RuntimeError."""
    capsys.readouterr()
    rc = main(["evaluate", str(finished / "policy.d3"), "--env", "MountainCarContinuous-v0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "observations of shape (3,)" in err[0], err


def test_evaluate_refuses_tampered_and_truncated_d3(finished, tmp_path, capsys):
    import shutil

    p = tmp_path / "policy.d3"
    shutil.copyfile(finished / "policy.d3", p)
    shutil.copyfile(finished / "policy.d3.sha256", tmp_path / "policy.d3.sha256")
    p.write_bytes(p.read_bytes() + b"\0")
    assert main(["evaluate", str(p), "--env", "Pendulum-v1", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "differs from the recorded" in err[0]
    t = tmp_path / "truncated.d3"
    t.write_bytes((finished / "policy.d3").read_bytes()[:100])
    args = ["evaluate", str(t), "--env", "Pendulum-v1", "--episodes", "1", "--trust-pickle"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error:") and "not a d3rlpy policy, or a damaged one" in err[-1]
    assert "Traceback" not in "\n".join(err)


FAULT_POINTS = int(os.environ.get("O2O_FAULT_POINTS", "8"))


def _fault_targets():
    """Where faults are injected: fine-tuning, evaluation, and every atomic write's rename."""
    from o2o_select.core import fsutil
    from o2o_select.rl.live import LiveArena

    return {
        "finetune": (LiveArena, "perform_finetune"),
        "evaluate": (LiveArena, "perform_evaluate"),
        "write": (fsutil.os, "replace"),
    }


def _reference_counts(dataset, pool, out, monkeypatch):
    """An uninterrupted run in ``out``; how often it passed each fault target."""
    targets = _fault_targets()
    counts = dict.fromkeys(targets, 0)

    def counting(name, real):
        def wrapper(*a, **kw):
            counts[name] += 1
            return real(*a, **kw)

        return wrapper

    for name, (obj, attr) in targets.items():
        monkeypatch.setattr(obj, attr, counting(name, getattr(obj, attr)))
    assert main(run_args(dataset, pool, out, budget=1200)) == 0
    monkeypatch.undo()
    return counts


def _seeded_points(counts, n, seed):
    """``n`` distinct (target, k-th call) points, seeded; the last evaluation always among them."""
    rng = np.random.default_rng(seed)
    names = sorted(counts)
    points = {("evaluate", counts["evaluate"])}
    while len(points) < min(n, sum(counts.values())):
        name = names[int(rng.integers(len(names)))]
        points.add((name, int(rng.integers(1, counts[name] + 1))))
    return points


@pytest.mark.slow
def test_seeded_kill_points_always_resume_within_budget(
    dataset, pool, tmp_path, monkeypatch, capsys
):
    """Fault injection: the run is stopped (as by Ctrl-C) at seeded random points -- inside
    fine-tuning and evaluations after their charge (the last evaluation always among them) and
    inside atomic writes before the rename (checkpoints, meta, results) -- then resumed to the
    end: every time it finishes with a report, spent <= budget, and the ledger equals the journal.
    ``O2O_FAULT_POINTS=20`` runs more."""
    targets = _fault_targets()
    total = _reference_counts(dataset, pool, tmp_path / "ref", monkeypatch)
    points = _seeded_points(total, FAULT_POINTS, seed=8)
    outcomes = []
    for n, k in sorted(points):
        out = tmp_path / f"{n}-{k}"
        obj, attr = targets[n]
        real = getattr(obj, attr)
        seen = [0]

        def dying(*a, _real=real, _k=k, _seen=seen, **kw):
            _seen[0] += 1
            if _seen[0] == _k:
                raise KeyboardInterrupt
            return _real(*a, **kw)

        monkeypatch.setattr(obj, attr, dying)
        rc = main(run_args(dataset, pool, out, budget=1200))
        monkeypatch.undo()
        assert rc in (0, 130), (n, k, capsys.readouterr().err[-2000:])
        if not (out / "config.json").is_file():
            outcomes.append((n, k, "killed before the run folder existed"))
            continue
        assert main(["run", "--resume", str(out)]) == 0, (n, k, capsys.readouterr().err[-2000:])
        rep = json.loads((out / "report.json").read_text())
        journal = [
            json.loads(x) for x in (out / "online/ours/journal.jsonl").read_text().splitlines()
        ]
        charged = sum(e["steps"] for e in journal if e.get("event") == "charge")
        assert rep["spent"] == charged <= 1200, (n, k)
        assert rep["selected"]["candidate"] in {p["name"] for p in POOL}
        outcomes.append((n, k, f"rc {rc}, resumed, spent {rep['spent']}"))
    print("\n".join(f"fault point {n} #{k}: {o}" for n, k, o in outcomes))
    assert len(outcomes) == len(points)


KILL_POINTS = int(os.environ.get("O2O_KILL_POINTS", "4"))

_KILLER = r"""
import os, signal, sys
from o2o_select.core import fsutil
from o2o_select.rl.live import LiveArena
from o2o_select.cli import main
name, k = sys.argv[1], int(sys.argv[2])
obj, attr = {"finetune": (LiveArena, "perform_finetune"),
             "evaluate": (LiveArena, "perform_evaluate"),
             "write": (fsutil.os, "replace")}[name]
real, seen = getattr(obj, attr), [0]
def dying(*a, **kw):
    seen[0] += 1
    if seen[0] == k:
        os.kill(os.getpid(), signal.SIGKILL)  # no handler, no finally, no flush: a real crash
    return real(*a, **kw)
setattr(obj, attr, dying)
sys.exit(main(sys.argv[3:]))
"""


def test_sigkilled_at_seeded_points_always_resumes_within_budget(
    dataset, pool, tmp_path, monkeypatch
):
    """As the fault-injection test above, but the process is SIGKILLed at each point (no
    exception unwinds, nothing is flushed or closed): every resume still ends in a report
    with spent <= budget and the ledger equal to the journal.  ``O2O_KILL_POINTS=12`` runs more."""
    counts = _reference_counts(dataset, pool, tmp_path / "ref", monkeypatch)
    points = _seeded_points(counts, KILL_POINTS, seed=9)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    ref = json.loads((tmp_path / "ref" / "report.json").read_text())
    keep = ("candidate", "checkpoint", "estimate", "spent")

    def steps(rep):
        return [{k: h[k] for k in keep} for h in rep["history"]]

    outcomes = []
    for n, k in sorted(points):
        out = tmp_path / f"{n}-{k}"
        r = subprocess.run(
            [sys.executable, "-c", _KILLER, n, str(k), *run_args(dataset, pool, out, budget=1200)],
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
        )
        assert r.returncode == -signal.SIGKILL, (n, k, r.returncode, r.stderr[-1500:])
        if not (out / "config.json").is_file():
            outcomes.append((n, k, "killed before the run folder existed"))
            continue  # nothing to resume, nothing spent
        assert main(["run", "--resume", str(out)]) == 0, (n, k)
        rep = json.loads((out / "report.json").read_text())
        journal = [
            json.loads(x) for x in (out / "online/ours/journal.jsonl").read_text().splitlines()
        ]
        charged = sum(e["steps"] for e in journal if e.get("event") == "charge")
        assert rep["spent"] == charged <= 1200, (n, k)
        assert rep["selected"]["candidate"] in {p["name"] for p in POOL}
        # A kill inside an action after its charge leaves the charge spent (the interactions
        # happened), so the history can differ from the uninterrupted run's; say which did.
        same = steps(rep) == steps(ref) and rep["selected"] == ref["selected"]
        outcomes.append(
            (
                n,
                k,
                f"resumed, spent {rep['spent']}, "
                f"{'same history and pick as uninterrupted' if same else 'history differs'}",
            )
        )
    print("\n".join(f"SIGKILL at {n} #{k}: {o}" for n, k, o in outcomes))
    assert len(outcomes) == len(points)


def test_safe_policy_format_loads_weights_only_and_is_preferred(finished, tmp_path, capsys):
    import shutil

    import d3rlpy
    import torch

    from o2o_select.rl.pool import load_safe

    assert isinstance(torch.load(finished / "policy.pt", weights_only=True), dict)
    x = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    a = d3rlpy.load_learnable(str(finished / "policy.d3"), device="cpu:0").predict(x)
    assert np.allclose(load_safe(finished / "policy.pt").predict(x), a)
    rep = json.loads((finished / "report.json").read_text())
    sel = rep["selected"]
    out = tmp_path / "exported.pt"
    assert (
        main(
            [
                "export",
                str(finished),
                "--candidate",
                sel["candidate"],
                "--checkpoint",
                str(sel["checkpoint"]),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert np.allclose(load_safe(out).predict(x), a)
    # o2o evaluate prefers the safe pair next to a .d3: a tampered policy.pt is refused
    d = tmp_path / "copy"
    d.mkdir()
    for n in ("policy.d3", "policy.d3.sha256", "policy.pt", "policy.json"):
        shutil.copyfile(finished / n, d / n)
    (d / "policy.pt").write_bytes((d / "policy.pt").read_bytes() + b"\0")
    capsys.readouterr()
    assert main(["evaluate", str(d / "policy.d3"), "--env", "Pendulum-v1", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sha256 differs" in err[0]
    # a pickle posing as weights is refused by weights_only
    import pickle

    evil = pickle.dumps(print)  # a global reference: not a tensor
    (d / "policy.pt").write_bytes(evil)
    doc = json.loads((d / "policy.json").read_text())
    import hashlib

    doc["weights_sha256"] = hashlib.sha256(evil).hexdigest()
    (d / "policy.json").write_text(json.dumps(doc))
    assert main(["evaluate", str(d / "policy.pt"), "--env", "Pendulum-v1", "--episodes", "1"]) == 2
    assert "not a loadable o2o policy" in capsys.readouterr().err


def test_strategies_run_at_once_on_ray_as_they_do_one_after_another(
    finished, dataset, pool, tmp_path
):
    """With workers, each strategy's online stage is a Ray task of its own; the outcome
    (every step, every pick) is that of the in-process run."""
    import ray

    out = tmp_path / "par"
    args = run_args(dataset, pool, out, strategy=("ours", "oe", "ft"))
    args[args.index("--workers") + 1] = "2"
    try:
        assert main(args) == 0
    finally:  # Ray's forwarded worker logs must not reach a later test's captured stderr
        ray.shutdown()
    par = json.loads((out / "report.json").read_text())
    seq = json.loads((finished / "report.json").read_text())
    for s in ("ours", "oe", "ft"):
        keep = ("candidate", "checkpoint", "estimate", "spent")
        assert [{k: h[k] for k in keep} for h in par["strategies"][s]["history"]] == [
            {k: h[k] for k in keep} for h in seq["strategies"][s]["history"]
        ], s
        assert par["strategies"][s]["selected"] == seq["strategies"][s]["selected"], s
    assert seq["strategies"]["ours"]["process"]["pid"] == os.getpid()
    assert os.getpid() not in {par["strategies"][s]["process"]["pid"] for s in ("ours", "oe", "ft")}
    # resuming the finished run re-reads the journals here: no Ray started for nothing
    assert main(["run", "--resume", str(out), "--workers", "2"]) == 0
    assert not ray.is_initialized()
    again = json.loads((out / "report.json").read_text())
    assert {s: again["strategies"][s]["selected"] for s in ("ours", "oe", "ft")} == {
        s: par["strategies"][s]["selected"] for s in ("ours", "oe", "ft")
    }


def test_config_show_of_a_run_folder_loads_back_to_its_config(finished, capsys, tmp_path):
    """``o2o config show RUN`` prints a file ``o2o run --config`` reruns the run from."""
    from o2o_select.experiments.live_run import load_run_config
    from o2o_select.experiments.runconfig import load_run_toml

    capsys.readouterr()
    assert main(["config", "show", str(finished)]) == 0
    f = tmp_path / "again.toml"
    f.write_text(capsys.readouterr().out)
    assert load_run_toml(f) == load_run_config(finished)


def test_an_env_factory_run_logs_every_online_step_to_tensorboard(
    dataset, pool, tmp_path, monkeypatch
):
    """`o2o run --env module:factory` on an unregistered env, with --tracker tensorboard."""
    pytest.importorskip("torch.utils.tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (tmp_path / "o2o_my_envs.py").write_text(
        "import gymnasium as gym\n\n\ndef pendulum(**kw):\n"
        "    return gym.make('Pendulum-v1', **kw)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "r"
    args = run_args(dataset, pool, out)
    args[args.index("Pendulum-v1")] = "o2o_my_envs:pendulum"
    assert main([*args, "--tracker", "tensorboard"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["env"] == "o2o_my_envs:pendulum"
    journal = [
        json.loads(x) for x in (out / "online" / "ours" / "journal.jsonl").read_text().splitlines()
    ]
    charges = [e for e in journal if e["event"] == "charge"]
    ea = EventAccumulator(str(out / "tensorboard" / "ours"))
    ea.Reload()
    spent = ea.Scalars("o2o/spent")
    # One point per online step, at the ledger's running total; the last is the report's spend.
    assert len(spent) == len(charges)
    running = np.cumsum([c["steps"] for c in charges]).tolist()
    assert [e.value for e in spent] == running and running[-1] == report["spent"]
    assert {"o2o/estimate", "o2o/switch", "o2o/ucb"} <= set(ea.Tags()["scalars"])
    sys.modules.pop("o2o_my_envs", None)


def test_tracker_options_are_checked_before_any_work(dataset, pool, tmp_path, capsys):
    out = tmp_path / "r"
    assert main([*run_args(dataset, pool, out), "--tracker", "wandb"]) == 2
    assert "--tracker 'wandb': choose from tensorboard, mlflow" in capsys.readouterr().err
    assert main([*run_args(dataset, pool, out), "--tracker-dir", str(tmp_path / "t")]) == 2
    assert "--tracker-dir needs --tracker" in capsys.readouterr().err
    assert not out.exists()


def _hold_lock(folder):
    """A second process that holds ``folder``'s lock until killed; its Popen."""
    code = (
        "import sys, time; from pathlib import Path\n"
        "from o2o_select.experiments.live_run import lock_run_dir\n"
        "lock_run_dir(Path(sys.argv[1])); print('locked', flush=True); time.sleep(600)\n"
    )
    folder.mkdir(parents=True, exist_ok=True)
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "locked"
    return holder


@pytest.mark.parametrize("command", ["bank build", "experiment"])
def test_bank_build_and_experiment_folders_are_locked(tmp_path, capsys, command):
    """Issue 22.11: `o2o bank build --out DIR` ignored DIR/.lock; `o2o experiment` folders had
    no lock, so two experiments on one folder both proceeded."""
    import o2o_select.cli.bankbuild  # noqa: F401  (registers `bank build`)

    folder = tmp_path / "shared"
    holder = _hold_lock(folder)
    try:
        if command == "bank build":
            args = ["bank", "build", "--env", "Pendulum-v1", "--dataset", "random"]
            args += ["-J", "1", "-M", "1", "-o", str(tmp_path / "b.json.gz"), "--out", str(folder)]
        else:
            tiny = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "tiny.toml")
            args = ["experiment", tiny, "--out", str(folder), "--workers", "1", "-q"]
        capsys.readouterr()
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("error:"), err
        assert f"in use by another o2o process (pid {holder.pid})" in err[-1], err
        assert sorted(p.name for p in folder.iterdir()) == [".lock"]  # nothing was done
    finally:
        holder.kill()
        holder.wait()
