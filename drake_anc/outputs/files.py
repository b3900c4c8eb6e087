"""Files a run leaves: written atomically (:func:`atomic_write_text`,
:func:`atomic_write_bytes`, :func:`atomic_savez`: a temporary file beside the
target, then ``os.replace``), result folders built under a hidden name and
published whole (:class:`OutputFolder`, :func:`publish`), their destinations
checked before anything runs (:func:`check_destination`,
:func:`check_study_destination`), the default places (:func:`default_root`,
:func:`default_run_folder`) and the record of what ran (:func:`provenance`).

See docs/apps.md, "simulate" (the folder) and "Exit codes, and what each
leaves on disk"."""

from __future__ import annotations

import contextlib
import ctypes
import datetime
import errno
import hashlib
import io
import itertools
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

from ..paths import PACKAGE


class OutputError(OSError):
    """The destination cannot be written; the message says why, in one line."""


class HeldInterrupt(KeyboardInterrupt):
    """A Ctrl-C or SIGTERM that arrived while :func:`held_signals` held it:
    the block it waited for is complete."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _default_mode(directory: bool) -> int:
    return (0o777 if directory else 0o666) & ~_umask()


def atomic_write_bytes(path, data: bytes) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _default_mode(False))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_savez(path, compressed=True, **arrays) -> None:
    """``numpy.savez_compressed`` (``numpy.savez`` when not ``compressed``)
    written atomically."""
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def _check_place(out: Path, option: str = "--out") -> None:
    """``out``'s nearest existing ancestor is a folder this user can write in
    (missing parents are created later, when the folder is made)."""
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{option} {out}: {parent} is a file, not a folder")
            break
        if parent.is_symlink():
            raise OutputError(f"{option} {out}: {parent} is a broken symbolic link")
    else:  # pragma: no cover - "/" exists
        parent = Path("/")
    where = f"in {parent}" if parent == out.parent else f"{out.parent} (in {parent})"
    _probe(parent, f"{option} {out}: cannot write {where}")


def check_file_destination(path, option: str) -> Path:
    """Checks, before anything runs, that the file ``path`` (given as
    ``option``) can be written atomically (a temporary file beside it, then a
    rename): not a folder or a broken symbolic link, its parent a folder this
    user can write in, or creatable (missing parents are created when the
    file is written).  An existing file is replaced.  Writes nothing.
    Returns the absolute path.  Raises :class:`OutputError`."""
    path = Path(os.path.abspath(path))
    if path.is_dir():
        raise OutputError(f"{option} {path} is a folder, not a file")
    if path.is_symlink() and not path.exists():
        raise OutputError(f"{option} {path} is a broken symbolic link")
    if path.exists() and not path.is_file():
        raise OutputError(f"{option} {path} is not a regular file")
    _check_place(path, option)
    return path


def _probe(folder: Path, message: str) -> None:
    """Makes and removes a folder in ``folder``, or raises OutputError(message: why)."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".drake_anc-probe-", dir=folder))
    except OSError as e:
        raise OutputError(f"{message}: {e.strerror or e}") from None


def is_result_folder(path: Path) -> bool:
    """A folder an app published: ``simulate``'s (summary.json and
    scenario.yaml in it), ``lcm_measure``'s (report.json and scenario.yaml)
    or a study's (study.json)."""
    return ((path / "summary.json").is_file() or (path / "report.json").is_file()) \
        and (path / "scenario.yaml").is_file() or (path / "study.json").is_file()


def _not_a_result(path: Path) -> str:
    """Why the folder ``path`` is no result (:func:`is_result_folder`), in a few words."""
    record = next((n for n in ("summary.json", "report.json") if (path / n).is_file()), None)
    if record is None:
        return "no summary.json, report.json or study.json"
    return f"{record} but no scenario.yaml"


def _replaceable(path: Path) -> bool:
    """What ``--force`` may replace: nothing, a file or a link, an empty
    folder, or an earlier result; never a folder of the user's own."""
    if not path.is_dir() or path.is_symlink():
        return True
    return not any(path.iterdir()) or is_result_folder(path)


def check_destination(out: Path, force: bool) -> Path:
    """Checks, before anything runs, that a result folder can be published at
    ``out``: refuses an existing one without ``force``, with ``force`` anything
    but a file, an empty folder or an earlier result (``--force`` never
    deletes a folder of the user's own), a parent that is a file, and a place
    the user cannot write.  Writes nothing.  Returns the absolute path.
    Raises :class:`OutputError`."""
    out = Path(os.path.abspath(out))
    _check_place(out)
    if out.exists() or out.is_symlink():
        if not force:
            raise OutputError(f"--out {out} already exists; pass --force to replace it")
        if not _replaceable(out):
            raise OutputError(f"--out {out} is a folder that holds no earlier result ({_not_a_result(out)}); "
                              f"--force replaces only a result, a file or an empty folder")
    return out


def default_root() -> Path:
    """Where the apps' default folders (``runs/``, ``sweeps/``, ...) go: the
    checkout for an editable install, else the working directory."""
    return PACKAGE.parent if (PACKAGE.parent / "pyproject.toml").is_file() else Path.cwd()


#: The default run folders this process has named (two runs in one process, the same second).
_NAMED = set()


def default_run_folder(root, name: str, now: datetime.datetime = None) -> Path:
    """``root/runs/<name>-<date>-<time>-<pid>``, the default folder of a run
    started ``now``: two runs started together (the same second) get
    different folders, the process id telling them apart (no two running
    processes share it); a name this process has already given, or that
    exists, gets ``-2``, ``-3``, ... added.  Writes nothing (:func:`publish`
    refuses to replace what appears there meanwhile)."""
    now = now or datetime.datetime.now()
    stem = Path(root) / "runs" / f"{name}-{now:%Y%m%d-%H%M%S}-{os.getpid()}"
    for k in itertools.count(1):
        out = Path(os.path.abspath(stem if k == 1 else f"{stem}-{k}"))
        if out not in _NAMED and not (out.exists() or out.is_symlink()):
            _NAMED.add(out)
            return out


def check_study_destination(out: Path, kind: str, name: str, force: bool) -> Path:
    """Checks, before anything runs, the folder of a study (``kind`` "sweep"
    or "comparison", ``name`` its name): new, empty, or the same study's
    (resumed); a file, another study's folder or a non-empty folder that is
    no study's are refused without ``force`` (with it, a file is replaced by
    the folder and a folder is written into: nothing in it is deleted).
    Writes nothing.  Raises :class:`OutputError`."""
    out = Path(os.path.abspath(out))
    _check_place(out)
    if out.is_symlink() and not out.exists():
        raise OutputError(f"--out {out} is a broken symbolic link")
    if out.exists() and not out.is_dir():
        if not force:
            raise OutputError(f"--out {out} is a file; pass --force to replace it with the {kind} folder")
        return out
    if out.is_dir():
        record = out / "study.json"
        if record.exists():
            try:
                info = json.loads(record.read_text())
                held = (info.get("kind"), info.get("name")) if isinstance(info, dict) else (None, None)
            except (OSError, ValueError):
                held = (None, None)
            if held != (kind, name) and not force:
                what = f"the {held[0]} {held[1]!r}" if held[0] else "an unreadable study.json"
                raise OutputError(f"--out {out} holds {what}, not the {kind} {name!r}; choose another --out "
                                  f"or pass --force to add to it")
        elif any(out.iterdir()) and not force:
            raise OutputError(f"--out {out} is a non-empty folder that is no study's (no study.json); choose a "
                              f"new or empty folder, or pass --force to write into it")
        _probe(out, f"--out {out}: cannot write in it")
    return out


def make_study_folder(out: Path) -> Path:
    """Creates the checked study folder ``out`` and its ``runs/`` (a file at
    ``out``, allowed by ``--force``, is replaced).  Returns ``out / "runs"``."""
    try:
        if out.exists() and not out.is_dir():
            out.unlink()
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot create the folder: {e.strerror or e}") from None
    return out / "runs"


class OutputFolder:
    """A result folder under construction (module docstring).

    ``with OutputFolder(out, force) as folder: ... folder.path / "x"`` builds
    in the temporary folder; :meth:`publish` moves it to ``out`` whole; leaving
    the ``with`` without publishing (an exception, Ctrl-C) removes it."""

    def __init__(self, out, force=False):
        self.out = check_destination(Path(out), force)
        self.force = force
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.incomplete-", dir=self.out.parent))
        except OSError as e:
            raise OutputError(f"--out {self.out}: cannot create it: {e.strerror or e}") from None
        os.chmod(self.path, _default_mode(True))
        self.published = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if not self.published:
            shutil.rmtree(self.path, ignore_errors=True)
        return False

    def publish(self):
        """Raises :class:`OutputError` (the temporary folder is then removed
        on leaving the ``with``) when ``out`` can no longer be written:
        :func:`publish`."""
        try:
            publish(self.path, self.out, force=self.force)
        except HeldInterrupt:  # in place: what is left at self.path is the replaced result
            self.published = True
            raise
        self.published = True
        return self.out


def publish(tmp: Path, out: Path, force: bool = True) -> None:
    """Moves the complete folder ``tmp`` to ``out`` with Ctrl-C, SIGTERM and
    SIGHUP held back, checking again what is at ``out`` now (:func:`check_destination`
    checked it when the run started; another run may have published there
    since, or the user made a folder there):

    * nothing: ``tmp`` is renamed to ``out``, atomically refusing to replace
      anything that appears at the last moment (Linux ``renameat2(RENAME_NOREPLACE)``);
    * something, without ``force``: :class:`OutputError`, nothing replaced;
    * with ``force``, an earlier result, an empty folder or a file is exchanged
      atomically with ``tmp`` (``renameat2(RENAME_EXCHANGE)``), so ``out`` is
      always a complete result; what was exchanged out is checked once more
      (it could have changed between the check and the exchange) and then
      removed; a folder that holds no result is put back and
      :class:`OutputError` raised.  Where the exchange is not available, the
      old one is first renamed aside (and checked there).

    The signals are held by Python handlers that only record them (a thread
    mask would not do: a signal delivered to another thread, Meshcat's server
    for one, would still interrupt this one); a held signal raises
    :class:`HeldInterrupt` once the swap is done."""
    with held_signals():
        if _rename_noreplace(tmp, out):
            return
        if not force:
            raise OutputError(f"--out {out} appeared while this run ran (another run published there?); it is "
                              f"left as it is and this run's result is not kept: rerun with another --out, or "
                              f"--force to replace it")
        if not _replaceable(out):
            raise _made_meanwhile(out)
        if _exchange(tmp, out):
            if not _replaceable(tmp):  # made between the check and the exchange: back in place
                if not _exchange(tmp, out):  # pragma: no cover - the exchange just worked
                    raise OSError(f"cannot put {out} back: it is at {tmp}")
                raise _made_meanwhile(out)
            _remove_replaced(tmp)
        else:
            old = out.with_name(f".{out.name}.incomplete-old-{os.getpid()}")
            out.rename(old)
            if not _replaceable(old):
                old.rename(out)
                raise _made_meanwhile(out)
            try:
                tmp.rename(out)
            except BaseException:
                old.rename(out)  # the previous result back in place
                raise
            _remove_replaced(old)


def _made_meanwhile(out: Path) -> OutputError:
    return OutputError(f"--out {out} is now a folder that holds no earlier result ({_not_a_result(out)}); it is "
                       f"left as it is and this run's result is not kept (--force replaces only a result, a file "
                       f"or an empty folder)")


def _remove_replaced(path: Path) -> None:
    """Removes the replaced result once the new one is in place; an
    interrupt here (under its ``.incomplete-`` name it looks unfinished) is
    one after completion."""
    try:
        _remove(path)
    except KeyboardInterrupt:
        raise HeldInterrupt from None


@contextlib.contextmanager
def held_signals():
    """Ctrl-C, SIGTERM and SIGHUP recorded, not acted on, inside the block;
    a held one raises :class:`HeldInterrupt` when the block is done (see
    :func:`publish` for why handlers and not a thread mask)."""
    held = []
    previous = {}
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        try:
            if signal.getsignal(s) is signal.SIG_IGN:
                continue
            previous[s] = signal.signal(s, lambda signum, frame: held.append(signum))
        except ValueError:  # not the main thread: nothing to hold
            pass
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if held:
        raise HeldInterrupt


def atomic_write_many(folder: Path, files: dict) -> None:
    """Writes ``{name: bytes}`` into ``folder`` as one change: every file
    goes to a temporary name first (an interrupt there leaves the old files),
    then all are renamed with the signals held."""
    folder = Path(folder)
    temps = {}
    try:
        for name, data in files.items():
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
            temps[name] = tmp
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, _default_mode(False))
        with held_signals():
            for name, tmp in temps.items():
                os.replace(tmp, folder / name)
    finally:
        for tmp in temps.values():
            if os.path.exists(tmp):
                os.unlink(tmp)


def check_report_destination(out: Path, force: bool) -> Path:
    """Checks a folder that reports are written into (kept, not replaced):
    existing, or creatable; a file there only with ``force`` (it is then
    replaced by the folder).  Writes nothing.  Raises :class:`OutputError`."""
    out = Path(os.path.abspath(out))
    _check_place(out)
    if out.exists() and not out.is_dir():
        if not force:
            raise OutputError(f"--out {out} is a file; pass --force to replace it with a folder")
    elif out.is_dir():
        _probe(out, f"--out {out}: cannot write in it")
    return out


def make_report_folder(out: Path) -> Path:
    try:
        if out.exists() and not out.is_dir():
            out.unlink()
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot create the folder: {e.strerror or e}") from None
    return out


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def _renameat2(a: Path, b: Path, flags: int):
    """``renameat2(a, b, flags)``: 0, the errno of a failure, or None where
    the system has no such call."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return None
    AT_FDCWD = -100
    if renameat2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), flags) == 0:
        return 0
    return ctypes.get_errno()


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swaps two paths; False where the system cannot."""
    return _renameat2(a, b, 2) == 0  # RENAME_EXCHANGE


def _rename_noreplace(tmp: Path, out: Path) -> bool:
    """Renames ``tmp`` to ``out`` if nothing is at ``out``: True when done,
    False when something is there.  Atomic with ``RENAME_NOREPLACE``; where
    the system or the file system lacks it, a check then a rename (which
    may still replace an empty folder made in between, never anything else)."""
    code = _renameat2(tmp, out, 1)  # RENAME_NOREPLACE
    if code == 0:
        return True
    if code == errno.EEXIST:
        return False
    if code not in (None, errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        raise OSError(code, os.strerror(code), str(out))
    if out.exists() or out.is_symlink():
        return False
    try:
        tmp.rename(out)
    except OSError as e:
        if e.errno in (errno.EEXIST, errno.ENOTEMPTY, errno.ENOTDIR, errno.EISDIR):
            return False
        raise
    return True


def _git(*args):
    try:
        r = subprocess.run(["git", "-C", str(PACKAGE.parent), *args], capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def provenance() -> dict:
    """What ran: Python, platform, the versions of the packages the results
    depend on, and, for a git checkout, its commit, whether it is modified and
    a hash of the modification (``git diff HEAD``, untracked files listed)."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("drake", "numpy", "numba", "scipy", "matplotlib", "dask", "drake_anc"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    commit = _git("rev-parse", "HEAD")
    out["git_commit"] = commit.decode().strip() if commit else None
    if commit:
        diff = _git("diff", "HEAD") or b""
        untracked = _git("ls-files", "--others", "--exclude-standard", "--", "drake_anc", "models",
                         "scenarios", "studies", "apps") or b""
        dirty = bool(diff.strip() or untracked.strip())
        out["git_dirty"] = dirty
        out["git_diff_sha256"] = hashlib.sha256(diff + b"\0" + untracked).hexdigest() if dirty else None
    return out


def json_safe(x):
    """NaN and infinities as None (JSON has no such numbers), numpy as Python,
    anything else unknown as its text (a record must never fail to be written)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, Path):
        return str(x)
    return str(x)
