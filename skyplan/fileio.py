"""Atomic writes and content digests: every artifact is written to a temporary name in its
folder and renamed into place, so an interrupted or failed step leaves the previous output
untouched (:func:`recover_dir` finishes an interrupted folder swap); :func:`file_digest` is
what manifests record to tell stale from fresh.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from skyplan.errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Temporary names: ".NAME.PID.XXXXXXXX[SUFFIX].tmp" (file or folder being written by process
# PID) and ".NAME.old" (the previous folder during a swap). Older releases wrote
# ".NAME.XXXXXXXX[SUFFIX].tmp" and ".NAME.old.PID"; both are recognised too.
_TMP_RE = re.compile(r"^\.(?P<name>.+?)\.(?:(?P<pid>\d+)\.)?[a-z0-9_]{8}(?:\.[^.]*)?\.tmp$")
_OLD_RE = re.compile(r"^\.(?P<name>.+)\.old(?:\.\d+)?$")
_fault_hits: dict[str, int] = {}


def _fault(point: str, path: Path) -> None:
    """Fault injection for the fault campaign (tests only): ``SKYPLAN_FAULT=POINT[#N]:ACTION``
    makes the N-th (default first) pass through ``point`` raise an OSError ``ACTION`` (ENOSPC,
    EROFS, EACCES, EIO) or kill the process (``kill``: SIGKILL, ``term``: SIGTERM)."""
    spec = os.environ.get("SKYPLAN_FAULT")
    if not spec:
        return
    want, _, action = spec.partition(":")
    name, _, nth = want.partition("#")
    if name != point:
        return
    _fault_hits[point] = _fault_hits.get(point, 0) + 1
    if _fault_hits[point] != int(nth or 1):
        return
    if action == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(5)  # SIGKILL arrives before this returns
    if action == "term":
        os.kill(os.getpid(), signal.SIGTERM)  # handled at once, or when no longer held
        return
    code = getattr(errno, action)
    raise OSError(code, os.strerror(code), str(path))


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def recover_dir(path: str | Path) -> None:
    """The recovery rule of the folder swap, applied before any new write of ``path``.

    A ``.NAME.old`` beside ``path`` means a swap was interrupted: when ``path`` is missing
    (killed between the two renames) the old folder — the last good output — is put back;
    when ``path`` exists the swap had completed and the old folder is deleted.
    """
    path = Path(path)
    if not path.parent.is_dir():
        return
    for old in sorted(path.parent.glob(f".{glob.escape(path.name)}.old*")):
        m = _OLD_RE.match(old.name)
        if m is None or m["name"] != path.name:
            continue
        if not path.exists():
            os.replace(old, path)
        else:
            _remove(old)


def remove_stale(folder: str | Path, recursive: bool = True) -> list[Path]:
    """Delete the temporary files and folders of dead processes under ``folder`` and finish
    interrupted folder swaps (:func:`recover_dir`); returns what was removed or restored."""
    folder = Path(folder)
    done: list[Path] = []
    if not folder.is_dir():
        return done
    for top, dirs, files in os.walk(folder):
        here = Path(top)
        for name in sorted(dirs + files):
            m = _TMP_RE.match(name)
            if m is not None and (m["pid"] is None or not _pid_alive(int(m["pid"]))):
                _remove(here / name)
                done.append(here / name)
            o = _OLD_RE.match(name)
            if o is not None:
                recover_dir(here / o["name"])
                done.append(here / o["name"])
        dirs[:] = [d for d in dirs if not (_TMP_RE.match(d) or _OLD_RE.match(d))
                   and (here / d).exists()] if recursive else []
    return done


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Defer SIGINT and SIGTERM (main thread) until the block is over."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = {signal.SIGINT, signal.SIGTERM}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def _tmp_prefix(path: Path) -> str:
    return f".{path.name}.{os.getpid()}."


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary file path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=path.suffix + ".tmp",
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644 & ~_umask())
        _fault("write", path)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; swap it in for ``path`` on success.

    The swap is two renames (``path`` -> ``.NAME.old``, temporary -> ``path``) and a delete;
    a process killed at any point leaves either the old or the new folder in place, or the old
    one under ``.NAME.old``, which :func:`recover_dir` (run first here and by every step at
    start, via :meth:`Workspace.recover`) puts back.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover_dir(path)
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_prefix(path), suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755 & ~_umask())
        _fault("swap-begin", path)
        old = path.with_name(f".{path.name}.old")
        had_old = path.exists()
        with _signals_held():  # SIGINT/SIGTERM wait until both renames are done
            if had_old:
                os.replace(path, old)
                _fault("swap-moved", path)
            try:
                os.replace(tmp, path)
            except BaseException:
                if had_old and not path.exists():
                    os.replace(old, path)  # put the previous folder back
                raise
            _fault("swap-placed", path)
        if had_old:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def write_text(path: str | Path, text: str) -> None:
    """Atomically write a text file."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def json_text(data: Any) -> str:
    """The JSON text skyplan writes (NaN is refused: JSON has none)."""
    return json.dumps(data, indent=1, allow_nan=False) + "\n"


def write_json(path: str | Path, data: Any) -> None:
    """Atomically write JSON."""
    write_text(path, json_text(data))


def read_json(path: str | Path, what: str = "file", kind: type = dict) -> Any:
    """Read JSON whose top level is a ``kind`` (object or list), turning a missing, broken or
    wrongly shaped file into one clear error."""
    return read_json_bytes(path, what, kind)[0]


def read_json_bytes(path: str | Path, what: str = "file", kind: type = dict,
                    fix: str = "run the step that writes it first") -> tuple[Any, bytes]:
    """:func:`read_json`, with the exact bytes the data was parsed from (one read: a digest
    of those bytes names what was parsed). ``fix``: what to do when the file is missing."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"missing {what}", str(path), fix)
    try:
        raw = path.read_bytes()
        data = json.loads(raw)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"unreadable {what} ({err})", str(path),
                         "rerun the step that writes it") from err
    if not isinstance(data, kind):
        names = {dict: "an object", list: "a list"}
        raise InputError(f"damaged {what}: the JSON holds {_json_kind(data)} where "
                         f"{names.get(kind, kind.__name__)} belongs", str(path),
                         "rerun the step that writes it")
    return data, raw


def _json_kind(data: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(data), "a number")


#: digests already taken by this process, keyed by the path and the stat of every file it
#: covers; see :func:`file_digest`
_DIGESTS: dict[tuple, str] = {}
#: a file changed less than this long before it was read may change again within the same
#: timestamp tick unseen: its digest is not kept (git's "racily clean" rule)
RACY_NS = 2_000_000_000


def stat_key(st: os.stat_result) -> tuple[int, ...]:
    """What any write, rename or replacement of a file changes: device, inode, size, mtime
    and ctime (the key of the caches of what a process read)."""
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def settled(stats: list[os.stat_result]) -> bool:
    """True when every file was last changed at least :data:`RACY_NS` ago: what was read of
    it may be kept under its :func:`stat_key`."""
    newest = max((max(st.st_mtime_ns, st.st_ctime_ns) for st in stats), default=0)
    return time.time_ns() - newest >= RACY_NS


#: the caches of what this process read (cleared together by :func:`forget_reads`)
_KEPT: list = [_DIGESTS]


def kept_reads(cache):
    """Register ``cache`` (a dict or list) with :func:`forget_reads`; returns it."""
    _KEPT.append(cache)
    return cache


def forget_reads() -> None:
    """Drop what this process kept of the files it read (digests, the last occupancy map)."""
    for cache in _KEPT:
        cache.clear()


def _walk_files(root: str) -> tuple[list[str], list[os.stat_result]]:
    """Relative paths ('/'-joined) and stats of the files under ``root`` (links followed as
    ``Path.is_file`` does), sorted as ``sorted(Path.rglob("*"))`` sorts them."""
    found: list[tuple[list[str], os.stat_result]] = []
    stack = [""]
    while stack:
        sub = stack.pop()
        with os.scandir(os.path.join(root, sub) if sub else root) as it:
            for e in it:
                r = f"{sub}/{e.name}" if sub else e.name
                if e.is_dir(follow_symlinks=False):
                    stack.append(r)
                elif e.is_file():
                    found.append((r.split("/"), e.stat()))
    found.sort(key=lambda x: x[0])
    return ["/".join(p) for p, _ in found], [st for _, st in found]


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file, or of a folder's files (names and contents, sorted).

    A step's manifest, the safety verdict and the export gate digest the same inputs (a scan
    folder of ~10 000 frames) several times in one process: a digest is reused while every
    file it covers has the same device, inode, size, mtime and ctime (any write, rename or
    replacement changes one of them) and was last changed at least :data:`RACY_NS` before
    it was read.
    """
    path = Path(path)
    is_dir = path.is_dir()
    if is_dir:  # relative names in pathlib's order (by parts), listed without Path objects
        rel, stats = _walk_files(str(path))
    else:
        rel, stats = [""], [os.stat(path)]
    key = (str(path.resolve()), is_dir,
           tuple((r, stat_key(st)) for r, st in zip(rel, stats, strict=True)))
    hit = _DIGESTS.get(key)
    if hit is not None:
        return hit
    h = hashlib.sha256()
    for r in rel:
        if is_dir:
            h.update(r.encode())
        with open(os.path.join(path, r) if is_dir else path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    digest = h.hexdigest()
    if settled(stats):
        if len(_DIGESTS) > 4096:
            _DIGESTS.clear()
        _DIGESTS[key] = digest
    return digest
