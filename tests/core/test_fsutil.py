"""The one atomic-write helper, and that the program writes files only through it."""

import os
import re
from pathlib import Path

import pytest

from o2o_select.core import fsutil

SRC = Path(__file__).resolve().parents[2] / "src" / "o2o_select"


def test_write_is_fsynced_renamed_and_leaves_no_temp(tmp_path, monkeypatch):
    synced: list[int] = []
    real = os.fsync
    monkeypatch.setattr(fsutil.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    out = tmp_path / "sub" / "a.json"
    fsutil.atomic_write_text(out, "one")
    assert out.read_text() == "one"
    assert len(synced) >= 3  # the file (handle, then path) and its folder
    assert sorted(p.name for p in out.parent.iterdir()) == ["a.json"]


def test_failed_write_keeps_the_old_content(tmp_path):
    out = tmp_path / "a.txt"
    fsutil.atomic_write_text(out, "old")
    with pytest.raises(RuntimeError), fsutil.atomic_output(out) as f:
        f.write(b"half")
        raise RuntimeError
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_new_files_honour_the_umask_and_old_files_keep_their_mode(tmp_path):
    old = os.umask(0o027)
    try:
        new = fsutil.atomic_write_text(tmp_path / "new.txt", "x")
        assert new.stat().st_mode & 0o777 == 0o640  # 0666 & ~027, not mkstemp's 0600
        kept = tmp_path / "kept.txt"
        kept.write_text("old")
        kept.chmod(0o604)
        fsutil.atomic_write_text(kept, "new")
        assert kept.stat().st_mode & 0o777 == 0o604
        with fsutil.atomic_path(tmp_path / "by-name.bin") as tmp:
            tmp.unlink()  # a writer that recreates the file 0600 (as mkstemp-based savers do)
            os.close(os.open(tmp, os.O_CREAT | os.O_WRONLY, 0o600))
        assert (tmp_path / "by-name.bin").stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)


def test_current_umask_is_read_without_changing_it():
    old = os.umask(0o037)
    try:
        assert fsutil._current_umask() == 0o037
        assert os.umask(0o037) == 0o037
    finally:
        os.umask(old)


def test_temp_names_are_unique(tmp_path):
    out = tmp_path / "a.bin"
    with fsutil.atomic_path(out) as t1, fsutil.atomic_path(out) as t2:
        assert t1 != t2 and t1.parent == t2.parent == tmp_path
        t1.write_bytes(b"1")
        t2.write_bytes(b"2")
    assert out.read_bytes() == b"1"  # the outer write lands last


def test_copy_and_sha(tmp_path):
    src = tmp_path / "s"
    src.write_bytes(b"x" * 10)
    fsutil.atomic_copy(src, tmp_path / "d" / "c")
    assert fsutil.sha256_file(tmp_path / "d" / "c") == fsutil.sha256_file(src)


# Direct ways of writing a file that bypass the helper.
FORBIDDEN = re.compile(
    r"\.write_text\(|\.write_bytes\(|os\.replace\(|shutil\.copyfile\(|\.savefig\(|"
    r"""open\([^)]*["'](?:w|wb|w\+b|x|xb)["']"""
)
ALLOWED = {
    ("core/fsutil.py", None),
    (
        "experiments/live_run.py",
        "shutil.copyfile(src, tmp)",
    ),  # inside atomic_path (hard-link fallback)
    ("rl/envs.py", 'open(os.devnull, "wb")'),
}


def test_every_file_is_written_through_the_helper():
    bad = []
    for p in SRC.rglob("*.py"):
        rel = p.relative_to(SRC).as_posix()
        if (rel, None) in ALLOWED:
            continue
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if FORBIDDEN.search(line) and not any(rel == f and s and s in line for f, s in ALLOWED):
                bad.append(f"{rel}:{n}: {line.strip()}")
    assert not bad, "\n".join(bad)


def test_gunzip_capped_streams_and_refuses_a_bomb_in_one_line():
    """Issue 22.4: a small .json.gz expanding without limit exhausted memory."""
    import gzip

    from o2o_select.core.errors import O2OError
    from o2o_select.core.fsutil import gunzip_capped

    assert gunzip_capped(gzip.compress(b"x" * 500), "f", limit=1000) == b"x" * 500
    two = gzip.compress(b"ab") + gzip.compress(b"cd")
    assert gunzip_capped(two, "f") == gzip.decompress(two) == b"abcd"
    for data, needle in (
        (gzip.compress(b"x" * 10_000), "expands to more than"),
        (gzip.compress(b"x" * 500)[:-9], "truncated"),
        (b"\x1f\x8bnot gzip", "not a valid gzip file"),
    ):
        with pytest.raises(O2OError, match=needle) as e:
            gunzip_capped(data, "f", limit=1000)
        assert "\n" not in str(e.value)


def test_input_files_must_be_regular_and_bounded(tmp_path):
    """Issue 22.13: a FIFO given as an input hung the command (open blocks for a writer)."""
    import os

    from o2o_select.core.errors import O2OError
    from o2o_select.core.fsutil import check_regular_file, read_input_bytes

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for p, needle in ((fifo, "named pipe"), (tmp_path, "folder"), (tmp_path / "no", "no such")):
        with pytest.raises(O2OError, match=needle):
            check_regular_file(p, "bank")
    big = tmp_path / "big"
    big.write_bytes(b"0" * 2048)
    assert read_input_bytes(big, limit=2048) == b"0" * 2048
    with pytest.raises(O2OError, match="larger than"):
        read_input_bytes(big, limit=2047)
