"""Writing outputs safely: checked before any work, written atomically.

* :func:`check_output` -- called before a command computes anything: the
  path is not a directory (or is one, for folder outputs), is not one of the
  command's inputs, and its folder exists (made if ``make_parents``) and is
  writable. A bad path costs nothing but the message.
* :func:`atomic_write_text` / :func:`atomic_write_bytes` -- the file is
  written to a temporary name in the same folder, flushed and fsynced, then
  renamed over the final name (:func:`os.replace`, atomic on POSIX): a reader
  sees the old file or the complete new one, never a part.
* :func:`available_memory` and :func:`check_memory` -- a request whose
  estimated memory exceeds what the machine has free (or the cap in the
  environment variable ``TRAJOPT_SAT_MAX_MEMORY``, bytes, e.g. ``8e9``) is
  refused with the estimate in the message, before anything is allocated.
"""

from __future__ import annotations

import math
import os
import secrets
from pathlib import Path
from typing import Iterable


class OutputPathError(ValueError):
    """An output path that cannot be written (names the option and the path)."""


def check_output(path: str | os.PathLike, *, option: str = "--out", inputs: Iterable[str | os.PathLike] = (),
                 folder: bool = False, make_parents: bool = True) -> Path:
    """Check an output path before any computation; return it as a Path.

    folder : the output is a folder (it may exist; it must not be a file);
    otherwise a file (it may exist and is then replaced; it must not be a
    folder). inputs : paths the command reads; writing over one of them is
    refused. make_parents : missing parent folders of a file output are
    created (else refused); a folder output is only checked (nothing is made).
    """
    p = Path(path)
    if str(path) == "":
        raise OutputPathError(f"{option}: empty path")
    resolved = p.resolve()
    for inp in inputs:
        if inp is not None and Path(inp).resolve() == resolved:
            raise OutputPathError(f"{option} {str(p)!r} is also an input of this command: it would be overwritten")
    if folder:
        if p.exists() and not p.is_dir():
            raise OutputPathError(f"{option} {str(p)!r} is an existing file, not a folder")
        target_dir = p
    else:
        if p.is_dir():
            raise OutputPathError(f"{option} {str(p)!r} is a folder; give a file name")
        target_dir = p.parent if str(p.parent) else Path(".")
    existing = target_dir
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise OutputPathError(f"{option} {str(p)!r}: {str(existing)!r} is a file, so the folder cannot be made")
    if existing != target_dir and not make_parents:
        raise OutputPathError(f"{option} {str(p)!r}: folder {str(target_dir)!r} does not exist")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {str(p)!r}: folder {str(existing)!r} is not writable")
    if not folder and p.exists() and not os.access(p, os.W_OK):
        raise OutputPathError(f"{option} {str(p)!r}: the file exists and is not writable")
    if make_parents and not folder:
        try:
            target_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputPathError(f"{option} {str(p)!r}: cannot make folder {str(target_dir)!r}: {exc}") from None
    return p


def output_folder(text: str) -> Path:
    """An argparse ``type`` for ``--out DIR`` options: the folder checked by :func:`check_output` (exit 2 if bad)."""
    import argparse

    try:
        return check_output(text, option="folder", folder=True)
    except OutputPathError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("folder ")) from None


def _create_temporary(folder: Path, prefix: str, suffix: str) -> tuple[int, str]:
    """A new file ``folder/prefix + random + suffix`` opened for writing, created with mode 0666 so the kernel
    applies the umask (and a folder's default ACL) exactly as for a plain ``open(path, "w")``."""
    for _ in range(100):
        name = os.path.join(folder, f"{prefix}{secrets.token_hex(6)}{suffix}")
        try:
            return os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666), name
        except FileExistsError:  # pragma: no cover - 48 random bits
            continue
    raise FileExistsError(f"no free temporary name like {prefix}*{suffix} in {folder}")  # pragma: no cover


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, prefix: str | None = None,
                       suffix: str = ".tmp") -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename).

    The temporary file is named ``prefix + random + suffix`` (default prefix
    ``.NAME.``); it is removed if anything fails before the rename. The file
    gets the permissions a plain ``open(path, "w")`` would give it: those of
    the file it replaces (setuid, setgid and sticky bits cleared), else
    ``0o666`` less the umask, applied by the kernel when the file is created
    (not the ``0o600`` of :func:`tempfile.mkstemp`). A symbolic link is written
    through, as a plain write does: its target is replaced and the link kept.
    """
    final = Path(path)
    if final.is_symlink():
        final = Path(os.path.realpath(final))
    try:
        mode: int | None = final.stat().st_mode & 0o777
    except OSError:
        mode = None
    fd, tmp = _create_temporary(final.parent if str(final.parent) else Path("."),
                                f".{final.name}." if prefix is None else prefix, suffix)
    try:
        with os.fdopen(fd, "wb") as fh:
            if mode is not None:
                os.fchmod(fh.fileno(), mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return final


def atomic_write_text(path: str | os.PathLike, text: str, **names) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (``names``: the temporary file's prefix and suffix)."""
    return atomic_write_bytes(path, text.encode("utf-8"), **names)


def available_memory() -> float:
    """Bytes the machine can give now (``MemAvailable`` of /proc/meminfo), capped by ``TRAJOPT_SAT_MAX_MEMORY``."""
    cap = os.environ.get("TRAJOPT_SAT_MAX_MEMORY")
    avail = math.inf
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = float(line.split()[1]) * 1024.0
                break
    except OSError:  # pragma: no cover - not Linux
        pass
    if cap:
        try:
            c = float(cap)
        except ValueError:
            raise ValueError(f"TRAJOPT_SAT_MAX_MEMORY must be a number of bytes, got {cap!r}") from None
        if not c > 0:
            raise ValueError(f"TRAJOPT_SAT_MAX_MEMORY must be positive, got {cap!r}")
        avail = min(avail, c)
    return avail


def format_bytes(n: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.1f} {unit}"
    return f"{n:.0f} B"


def check_memory(need: float, what: str, *, fraction: float = 0.8) -> None:
    """Refuse (MemoryError-free ValueError) a request estimated at ``need`` bytes beyond ``fraction`` of what is free."""
    have = available_memory()
    if need > fraction * have:
        raise ValueError(f"{what} needs about {format_bytes(need)} of memory; {format_bytes(have)} is available "
                         f"(set TRAJOPT_SAT_MAX_MEMORY to change the cap)")


__all__ = ["OutputPathError", "check_output", "output_folder", "atomic_write_bytes", "atomic_write_text", "available_memory",
           "format_bytes", "check_memory"]
