"""Helpers shared by the commands: outputs that never overwrite silently, crash-safe; JSON.

formopt never overwrites a file a user wrote. An output directory keeps a small
manifest (``.formopt-manifest.json``) of the files formopt itself wrote there, with
their SHA-256; such a file may be replaced by a later run as long as nobody changed
it since. Anything else that would be overwritten needs ``--force`` -- also a
symbolic link (it is replaced, never written through) and a single ``--out`` file.

Crash safety: every file is first written under a temporary name in the same
filesystem and renamed into place, so no output is ever half written. A directory's
outputs are staged in a hidden ``.formopt-staging-*`` folder inside it while the
command computes and moved in only at the end; the manifest says ``"complete":
false`` during those renames and is rewritten last, so a folder holds either the old
result, the new one, or a manifest that says it is incomplete. Two formopt processes
cannot write one folder at once (``flock`` on the folder).
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import math
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from formopt.exceptions import FormoptError

__all__ = [
    "write_atomic",
    "lock_directory",
    "MANIFEST",
    "OutputDir",
    "atomic_output",
    "open_output_dir",
    "output_path",
    "output_dir",
    "record_outputs",
    "print_json",
    "to_json",
    "json_safe",
    "abort_open_outputs",
]

MANIFEST = ".formopt-manifest.json"
_MANIFEST_TAG = "formopt_manifest"
_STAGING_PREFIX = ".formopt-staging-"
_STAGING_MARK = ".formopt-staging"
_TMP_INFIX = ".formopt-tmp-"
# Output directories opened and not yet committed: cli.main aborts them on any error.
_OPEN: list[OutputDir] = []


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# Temporary files are created 0600; installed files get the usual 0666 & ~umask.
_FILE_MODE = 0o666 & ~_umask()


# --- JSON ------------------------------------------------------------------------------
def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (nan, ±inf) replaced by ``None``.

    JSON has no such numbers; ``null`` is how formopt writes "not defined" (e.g. the
    value of a control step without an admissible candidate). NumPy scalars and
    arrays become Python numbers and lists.
    """
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy scalar or array
        return json_safe(obj.tolist())
    return obj


def to_json(obj: Any) -> str:
    """Strict JSON text of ``obj`` (non-finite numbers as ``null``), newline-terminated."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n"


def print_json(obj: Any) -> None:
    """Print one strict JSON object on stdout (non-finite numbers become ``null``)."""
    sys.stdout.write(to_json(obj))


# --- manifest --------------------------------------------------------------------------
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _is_regular(path: Path) -> bool:
    """A regular file itself (a symbolic link is not, whatever it points to)."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _read_manifest(directory: Path) -> dict[str, Any] | None:
    """formopt's manifest in ``directory``: ``{"files", "pending", "complete"}``.

    ``None`` when there is none; raises :class:`ValueError` when a file of that name
    exists but is not formopt's (a user's file, a link, another format).
    """
    path = directory / MANIFEST
    if not os.path.lexists(path):
        return None
    if not _is_regular(path) or os.path.getsize(path) > (16 << 20):
        raise ValueError("not a formopt manifest")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        raise ValueError("not a formopt manifest") from None
    if not isinstance(data, dict):
        raise ValueError("not a formopt manifest")
    if data.get(_MANIFEST_TAG) == 1:
        files, pending = data.get("files", {}), data.get("pending", {})
        if isinstance(files, dict) and isinstance(pending, dict):
            return {"files": {str(k): str(v) for k, v in files.items()},
                    "pending": {str(k): str(v) for k, v in pending.items()},
                    "complete": bool(data.get("complete", True))}
        raise ValueError("not a formopt manifest")
    # The first format: a bare {name: sha256} mapping.
    if all(isinstance(v, str) and len(v) == 64 for v in data.values()):
        return {"files": dict(data), "pending": {}, "complete": True}
    raise ValueError("not a formopt manifest")


def _manifest_or_empty(directory: Path) -> dict[str, Any]:
    try:
        return _read_manifest(directory) or {"files": {}, "pending": {}, "complete": True}
    except ValueError:
        return {"files": {}, "pending": {}, "complete": True}


def _write_manifest(directory: Path, files: Mapping[str, str], pending: Mapping[str, str],
                    complete: bool) -> None:
    data = {_MANIFEST_TAG: 1, "complete": complete, "files": dict(sorted(files.items()))}
    if pending:
        data["pending"] = dict(sorted(pending.items()))
    write_atomic(directory / MANIFEST, json.dumps(data, indent=1).encode() + b"\n")


def _ours(path: Path) -> bool:
    """Whether ``path`` was written by formopt and is unchanged since."""
    m = _manifest_or_empty(path.parent)
    digests = {m["files"].get(path.name), m["pending"].get(path.name)} - {None}
    return bool(digests) and _is_regular(path) and _sha256(path) in digests


# --- single files ----------------------------------------------------------------------
def _tmp_name(final: Path) -> Path:
    """A fresh hidden name beside ``final``, ending in its suffix (lower case: numpy and
    matplotlib choose the format, and numpy a name, from it)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}{_TMP_INFIX}", suffix=final.suffix.lower(),
                               dir=final.parent)
    os.close(fd)
    return Path(tmp)


def write_atomic(path: Path, data: bytes, *, durable: bool = False) -> None:
    """Write ``data`` to a fresh temporary beside ``path``, then rename it into place.

    A reader never sees half a file; ``durable`` also fsyncs it before the rename. On any
    error the temporary is removed and ``path`` is left as it was.
    """
    tmp = _tmp_name(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _install(tmp: Path, final: Path, replace: bool) -> None:
    """Move ``tmp`` to ``final`` in one step; without ``replace`` only if ``final`` is
    still absent at this moment (a hard link fails atomically if it exists)."""
    if replace:
        os.replace(tmp, final)
        return
    try:
        os.link(tmp, final)
    except FileExistsError:
        raise FormoptError(
            f"--out: {final} was created while formopt was computing; pass --force to "
            f"overwrite it"
        ) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        # No hard links here: reserve the name exclusively, then rename over it.
        try:
            os.close(os.open(final, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except FileExistsError:
            raise FormoptError(
                f"--out: {final} was created while formopt was computing; pass --force "
                f"to overwrite it"
            ) from None
        os.replace(tmp, final)
        return
    tmp.unlink()


def _os_error(what: Path, exc: OSError) -> FormoptError:
    return FormoptError(f"--out: cannot write {what} ({exc.strerror or exc})")


def output_path(path: str | Path, suffixes: tuple[str, ...], force: bool) -> Path:
    """Validate an output file path: known suffix, parent exists and is writable, no
    existing file or link (without ``force``). Write it with :func:`atomic_output`."""
    if str(path) == "":
        raise FormoptError("--out: expected a file name, got ''")
    out = Path(path)
    if out.suffix.lower() not in suffixes:
        raise FormoptError(
            f"--out: expected a file ending in {' or '.join(suffixes)}, got {str(out)!r}"
        )
    if out.is_dir():
        raise FormoptError(f"--out: {out} is a directory, expected a file name")
    if os.path.lexists(out) and not force:
        what = "is a symbolic link" if out.is_symlink() else "exists"
        raise FormoptError(f"--out: {out} {what}; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise FormoptError(f"--out: directory {out.parent} does not exist")
    try:
        _tmp_name(out).unlink()  # can we create a file there? (before any computing)
    except OSError as exc:
        raise _os_error(out, exc) from None
    return out


@contextmanager
def atomic_output(path: str | Path, force: bool) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s content to; install it on success.

    Without ``force`` the file must still be absent when it is installed (a file
    created meanwhile is never replaced); with ``force`` a file or link there is
    replaced (a link itself, never its target). On any error the temporary is removed.
    """
    final = Path(path)
    try:
        tmp = _tmp_name(final)
    except OSError as exc:
        raise _os_error(final, exc) from None
    try:
        yield tmp
        os.chmod(tmp, _FILE_MODE)
        _install(tmp, final, replace=force)
    except OSError as exc:
        raise _os_error(final, exc) from None
    finally:
        tmp.unlink(missing_ok=True)


# --- directories -----------------------------------------------------------------------
def _check_dir(out: Path, names: Iterable[str], force: bool) -> None:
    if os.path.lexists(out) and not out.exists():
        raise FormoptError(f"--out: {out} is a dangling symbolic link")
    if out.exists() and not out.is_dir():
        raise FormoptError(f"--out: {out} exists and is not a directory")
    if not out.is_dir():
        return
    if not force:
        _check_manifests(out, {Path(n).parent for n in names} | {Path(".")})
    for name in names:
        target = out / name
        for parent in reversed(Path(name).parents[:-1]):
            p = out / parent
            if os.path.lexists(p) and not p.is_dir():
                raise FormoptError(f"--out: {p} exists and is not a directory")
        if target.is_dir():
            raise FormoptError(f"--out: {target} is a directory, expected a file name")
        if not force and os.path.lexists(target) and not _ours(target):
            what = "is a symbolic link" if target.is_symlink() else "exists"
            raise FormoptError(f"--out: {target} {what}; pass --force to overwrite it")


def _check_manifests(out: Path, subdirs: Iterable[Path]) -> None:
    """Refuse to replace a file named like the manifest that formopt did not write."""
    for sub in sorted(subdirs):
        d = out / sub
        try:
            if d.is_dir():
                _read_manifest(d)
        except ValueError:
            raise FormoptError(f"--out: {d / MANIFEST} exists and is not formopt's "
                               f"manifest; pass --force to overwrite it") from None



def lock_directory(path: Path) -> int:
    """Create ``path`` and hold an exclusive ``flock`` on it; returns the descriptor.

    One writer per output folder: a second formopt process is refused at once rather
    than interleaving its files (or rows) with the first's. The lock ends with the
    descriptor (``os.close``) or the process.

    Raises
    ------
    FormoptError
        The folder cannot be created, or another process holds it.
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as exc:
        raise FormoptError(f"--out: cannot create directory {path} "
                           f"({exc.strerror or exc})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise FormoptError(f"--out: {path} is being written by another formopt "
                           f"process; wait for it or choose another folder") from None
    return fd

class OutputDir:
    """An output directory being written: locked, staged, committed at the end.

    Write every output under :attr:`staging` (same relative names as in the final
    folder; :meth:`sub` makes a subfolder there), then call :meth:`commit`. Until then
    the folder itself is unchanged. Use :func:`open_output_dir` to make one.
    """

    def __init__(self, path: Path, names: tuple[str, ...], force: bool) -> None:
        self.path = path
        self.names = names
        self.force = force
        self._lock_fd: int | None = None
        self.staging = path

    def _open(self) -> None:
        self._lock_fd = lock_directory(self.path)
        _OPEN.append(self)
        self._remove_stale_staging()
        try:
            self.staging = Path(tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=self.path))
            (self.staging / _STAGING_MARK).write_bytes(b"")
        except OSError as exc:
            self.abort()
            raise FormoptError(f"--out: cannot write in {self.path} "
                               f"({exc.strerror or exc})") from None

    def _remove_stale_staging(self) -> None:
        """Staging folders of killed runs (we hold the lock: nobody writes them)."""
        for p in self.path.glob(f"{_STAGING_PREFIX}*"):
            if p.is_dir() and not p.is_symlink() and (p / _STAGING_MARK).is_file():
                shutil.rmtree(p, ignore_errors=True)

    def sub(self, name: str) -> Path:
        """The staging subfolder ``name`` (created), for outputs in ``DIR/name/``."""
        p = self.staging / name
        p.mkdir(parents=True, exist_ok=True)
        return p

    def _staged(self) -> list[Path]:
        files = []
        for p in sorted(self.staging.rglob("*")):
            if p.is_dir() or p.name in (MANIFEST, _STAGING_MARK):
                continue
            files.append(p.relative_to(self.staging))
        return files

    def commit(self) -> list[Path]:
        """Move the staged files into the folder, manifest last; return their paths.

        A destination created by someone else while the command computed is never
        replaced without ``force`` (the staged outputs are then discarded).
        """
        try:
            staged = self._staged()
            digests = {rel: _sha256(self.staging / rel) for rel in staged}
            by_dir: dict[Path, list[Path]] = {}
            for rel in staged:
                by_dir.setdefault(rel.parent, []).append(rel)
            # Check everything before the first change to the folder.
            for rel in staged:
                final = self.path / rel
                for parent in reversed(rel.parents[:-1]):
                    p = self.path / parent
                    if os.path.lexists(p) and not p.is_dir():
                        raise FormoptError(f"--out: {p} exists and is not a directory")
                if final.is_dir():
                    raise FormoptError(f"--out: {final} is a directory, expected a file name")
                if not self.force and os.path.lexists(final) and not _ours(final):
                    raise FormoptError(f"--out: {final} was created while formopt was "
                                       f"computing; pass --force to overwrite it")
            if not self.force:
                _check_manifests(self.path, by_dir)
            manifests = {}
            for sub, rels in by_dir.items():
                d = self.path / sub
                d.mkdir(parents=True, exist_ok=True)
                m = _manifest_or_empty(d)
                pending = {r.name: digests[r] for r in rels}
                _write_manifest(d, m["files"], pending, complete=False)
                manifests[sub] = m
            for rel in staged:
                final = self.path / rel
                replace = self.force or os.path.lexists(final)
                _install(self.staging / rel, final, replace=replace)
            for sub, rels in by_dir.items():
                files = dict(manifests[sub]["files"])
                files.update({r.name: digests[r] for r in rels})
                _write_manifest(self.path / sub, files, {}, complete=True)
        except OSError as exc:
            self.abort()
            raise FormoptError(f"--out: cannot write in {self.path} "
                               f"({exc.strerror or exc})") from None
        except BaseException:
            self.abort()
            raise
        self.abort()  # removes the (now empty) staging folder, releases the lock
        return [self.path / rel for rel in staged]

    def abort(self) -> None:
        """Discard the staged files and release the folder (idempotent)."""
        if self.staging != self.path:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = self.path
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None
        if self in _OPEN:
            _OPEN.remove(self)


def open_output_dir(path: str | Path, names: Iterable[str], force: bool) -> OutputDir:
    """Check, create and lock an output folder; stage outputs in it (see :class:`OutputDir`).

    Refuses (without ``force``) if one of ``names`` (relative paths) or the manifest
    would replace a file or link the user wrote; always if a name is a directory or a
    folder on its path is a file; if the folder cannot be written (checked now, before
    any computing); or if another formopt process is writing it.
    """
    if str(path) == "":
        raise FormoptError("--out: expected a directory name, got ''")
    out = Path(path)
    names = tuple(names)
    _check_dir(out, names, force)
    od = OutputDir(out, names, force)
    od._open()
    return od


def abort_open_outputs() -> None:
    """Discard every output folder opened and not committed (on an error or a signal)."""
    for od in list(_OPEN):
        od.abort()


# --- the first interface, kept for callers that write directly -------------------------
def output_dir(path: str | Path, names: Iterable[str], force: bool) -> Path:
    """Check and create an output directory for direct writing (no staging, no lock).

    Prefer :func:`open_output_dir`. Files formopt wrote there before (recorded by
    :func:`record_outputs`, unchanged since) may be replaced without ``force``.
    """
    if str(path) == "":
        raise FormoptError("--out: expected a directory name, got ''")
    out = Path(path)
    _check_dir(out, tuple(names), force)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormoptError(f"--out: cannot create directory {out} ({exc.strerror})") from None
    return out


def record_outputs(paths: Iterable[str | Path]) -> None:
    """Note files formopt just wrote in their directories' manifests."""
    by_dir: dict[Path, list[Path]] = {}
    for p in paths:
        p = Path(p)
        by_dir.setdefault(p.parent, []).append(p)
    for directory, files in by_dir.items():
        m = _manifest_or_empty(directory)
        m["files"].update({f.name: _sha256(f) for f in files if _is_regular(f)})
        _write_manifest(directory, m["files"], {}, complete=True)
