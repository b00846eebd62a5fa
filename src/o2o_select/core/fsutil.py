"""Durable, atomic file writes: the one way the program writes a file.

Every file goes to a uniquely named temporary sibling (``tempfile.mkstemp``
in the destination folder, so two writers never share a temp file), is
flushed and ``fsync``'ed, renamed over the destination with ``os.replace``
and the folder is ``fsync``'ed, so after a crash the destination holds either
its old or its new content, never a mixture, and a completed write survives a
power loss.  No torch, no gymnasium.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import stat
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "SHA256_SUFFIX",
    "atomic_copy",
    "atomic_output",
    "atomic_path",
    "atomic_savefig",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_regular_file",
    "check_sha256",
    "copy_checked",
    "fsync_dir",
    "gunzip_capped",
    "read_input_bytes",
    "record_sha256",
    "sha256_file",
    "sha256_sidecar",
]


def fsync_dir(folder: str | Path) -> None:
    """``fsync`` a folder so that a rename inside it is durable (no-op where unsupported)."""
    try:
        fd = os.open(str(folder), os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:  # pragma: no cover - platforms without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on folders
        pass
    finally:
        os.close(fd)


def _fsync_path(path: str | Path) -> None:
    fd = os.open(str(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _current_umask() -> int:
    """The process umask, read without changing it where the platform allows."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):  # pragma: no cover - not Linux
        pass
    mask = os.umask(0o022)  # pragma: no cover - the only portable read is a write
    os.umask(mask)  # pragma: no cover
    return mask  # pragma: no cover


def _mode_for(dst: Path) -> int:
    """Permission bits for a new ``dst``: its current mode if it exists, else ``0o666 & ~umask``."""
    try:
        return dst.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~_current_umask()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a fresh temporary path next to ``path``; on success make it ``path``.

    For writers that want a file name (``algo.save``, ``h5py.File``): whatever
    they leave at the yielded path is fsync'ed and renamed over ``path``, and
    the folder is fsync'ed.  On an exception the temporary file is removed and
    ``path`` is untouched.

    Parameters
    ----------
    path
        The destination; its folder is created if missing.
    """
    dst = Path(path)
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
    os.close(fd)
    # mkstemp makes the file 0600, where a plain ``open`` honours the umask: a file
    # another user (or a cluster node) must read should not depend on how it was
    # written.  An existing destination keeps its mode.  Set after the writer, which
    # may have replaced the temporary file.
    mode = _mode_for(dst)
    try:
        yield Path(tmp)
        os.chmod(tmp, mode)
        _fsync_path(tmp)
        os.replace(tmp, dst)
        fsync_dir(dst.parent)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


@contextlib.contextmanager
def atomic_output(
    path: str | Path, mode: str = "wb", encoding: str | None = None
) -> Iterator[IO[Any]]:
    """Yield an open handle on a temporary sibling of ``path``; on success it becomes ``path``.

    Parameters
    ----------
    path
        The destination.
    mode
        ``"wb"``, ``"w+b"`` (readable, as h5py needs) or ``"w"`` (text).
    encoding
        Text encoding for ``"w"`` (default UTF-8).
    """
    if mode not in ("wb", "w+b", "w"):
        raise ValueError(f"atomic_output: unsupported mode {mode!r}")
    with atomic_path(path) as tmp:
        enc = (encoding or "utf-8") if "b" not in mode else None
        with open(tmp, mode, encoding=enc) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably; return ``path``."""
    with atomic_output(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and durably; return ``path``."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_copy(src: str | Path, dst: str | Path) -> Path:
    """Copy ``src``'s bytes to ``dst`` atomically and durably; return ``dst``."""
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return Path(dst)


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig`` (any matplotlib-like figure) to ``path`` atomically; return ``path``.

    The format is taken from the file's suffix (``png`` when it has none).
    """
    out = Path(path)
    fmt = out.suffix.lstrip(".") or "png"
    with atomic_output(out, "wb") as f:
        fig.savefig(f, format=fmt, **kwargs)
    return out


#: Suffix of the file that records a file's sha256 next to it (``policy.d3.sha256``).
SHA256_SUFFIX = ".sha256"


def sha256_sidecar(path: str | Path) -> Path:
    """Where ``path``'s recorded sha256 lives: ``<path>.sha256``."""
    p = Path(path)
    return p.with_name(p.name + SHA256_SUFFIX)


def record_sha256(path: str | Path, digest: str | None = None) -> str:
    """Record ``path``'s sha256 (or the given ``digest``) in ``<path>.sha256``; return it.

    The sidecar has ``sha256sum``'s format (``<hex>  <name>``), so
    ``sha256sum -c policy.d3.sha256`` checks it too.
    """
    p = Path(path)
    digest = digest or sha256_file(p)
    atomic_write_text(sha256_sidecar(p), f"{digest}  {p.name}\n")
    return digest


def check_sha256(path: str | Path, required: bool = True) -> str | None:
    """Verify ``path`` against its recorded sha256; return the digest.

    Parameters
    ----------
    path
        The file to check.
    required
        Refuse a file without a sidecar (``True``), or return ``None`` for it.

    Raises
    ------
    O2OError
        The sidecar is missing (when required) or malformed, or the file's
        sha256 differs from the recorded one (one line).
    """
    from o2o_select.core.errors import O2OError

    p = Path(path)
    side = sha256_sidecar(p)
    try:
        text = side.read_text(encoding="ascii", errors="replace")
    except FileNotFoundError:
        if required:
            raise O2OError(
                f"{p}: no recorded sha256 ({side.name} is missing); refusing to load a "
                "file this program did not write"
            ) from None
        return None
    except OSError as e:
        raise O2OError(f"{side}: unreadable ({e.strerror})") from None
    recorded = text.split()[0].lower() if text.split() else ""
    if len(recorded) != 64 or any(c not in "0123456789abcdef" for c in recorded):
        raise O2OError(f"{side}: not a sha256 record")
    try:
        actual = sha256_file(p)
    except OSError as e:
        raise O2OError(f"{p}: unreadable ({e.strerror})") from None
    if actual != recorded:
        raise O2OError(
            f"{p}: sha256 {actual[:16]}... differs from the recorded {recorded[:16]}...; "
            "the file was changed or damaged since it was written, refusing to load it"
        )
    return actual


def copy_checked(src: str | Path, dst: str | Path, required: bool = True) -> Path:
    """Copy ``src`` to ``dst`` atomically after verifying it; record ``dst``'s sha256.

    ``required``: refuse a ``src`` without a recorded sha256 (else its current
    bytes are trusted and recorded).
    """
    from o2o_select.core.errors import O2OError

    digest = check_sha256(src, required) or sha256_file(src)
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
        if sha256_file(tmp) != digest:
            raise O2OError(f"{src}: changed while being copied")
        record_sha256(dst, digest)
    return Path(dst)


#: The most bytes an input file (or a gzip file's content) may hold: 60 times the
#: largest bank of the suite (1 MB of JSON), and small enough that the parsed
#: objects (several times the text) fit a laptop's memory.
MAX_INPUT_BYTES = 64 * 2**20


def check_regular_file(path: str | Path, what: str = "file") -> Path:
    """Refuse, before opening it, a path that is not a regular file (a FIFO, a device, a folder).

    Opening a FIFO for reading blocks until a writer comes, so a named pipe given
    as an input would hang the command; a device could be endless.

    Raises
    ------
    O2OError
        One line naming the path and what it is instead.
    """
    from o2o_select.core.errors import O2OError

    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise O2OError(f"{p}: cannot read: no such file") from None
    except OSError as e:
        raise O2OError(f"{p}: cannot read: {e.strerror or e}") from None
    if not stat.S_ISREG(mode):
        kind = (
            "a folder"
            if stat.S_ISDIR(mode)
            else "a named pipe (FIFO)"
            if stat.S_ISFIFO(mode)
            else "a socket"
            if stat.S_ISSOCK(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "not a regular file"
        )
        raise O2OError(f"{p}: cannot read: it is {kind}, not a regular file (the {what})")
    return p


def read_input_bytes(path: str | Path, what: str = "file", limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of an input file: a regular file of at most ``limit`` bytes.

    Raises
    ------
    O2OError
        One line: not a regular file, unreadable, or larger than ``limit``.
    """
    from o2o_select.core.errors import O2OError

    p = check_regular_file(path, what)
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise O2OError(f"{p}: cannot read: {e.strerror or e}") from None
    if len(data) > limit:
        raise O2OError(f"{p}: the {what} is larger than {limit >> 20} MiB; refused")
    return data


def gunzip_capped(data: bytes, where: str, limit: int = MAX_INPUT_BYTES) -> bytes:
    """Decompress gzip ``data``, streaming, refusing content beyond ``limit`` bytes.

    A gzip bomb (a small file that expands to gigabytes) is refused after at most
    ``limit`` bytes were produced, instead of exhausting memory.  Concatenated
    gzip members are read as :func:`gzip.decompress` reads them.

    Raises
    ------
    O2OError
        One line naming ``where``: not gzip, truncated, or too large once expanded.
    """
    from o2o_select.core.errors import O2OError

    out: list[bytes] = []
    size = 0
    rest = data
    try:
        while rest:
            d = zlib.decompressobj(wbits=31)  # 31: a gzip header and trailer
            chunk_in = rest
            while chunk_in:
                piece = d.decompress(chunk_in, limit + 1 - size)
                size += len(piece)
                out.append(piece)
                if size > limit:
                    raise O2OError(
                        f"{where}: cannot read: expands to more than {limit >> 20} MiB "
                        "(a gzip bomb?); refused"
                    )
                chunk_in = d.unconsumed_tail
            if not d.eof:
                raise O2OError(f"{where}: cannot read: not a valid gzip file (truncated)")
            rest = d.unused_data.lstrip(b"\0")  # members may be followed by padding
    except zlib.error as e:
        raise O2OError(f"{where}: cannot read: not a valid gzip file ({e})") from None
    return b"".join(out)
