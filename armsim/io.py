"""File input and output that never leaves a corrupt or half-written result.

Writes are atomic: a temporary file in the same folder, flushed and synced, then renamed over
the target, so a reader never sees a half-written file, and an interrupted or failed write
(Ctrl-C, SIGTERM, a full disk, a file-size limit) leaves the old file (or none) in place and
no temporary file behind. A write that fails raises :class:`~armsim.errors.OutputError`
naming the file (``cannot write PATH: No space left on device``).

Reads of user files (:func:`read_json`, :func:`input_file`) turn every problem (missing, a
folder, a name too long, not UTF-8, bad JSON, duplicate keys, too large, nested too deeply)
into one error of the caller's type that names the file.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import stat
from pathlib import Path

from armsim.errors import OutputError, UserError, cut, short

MAX_JSON_BYTES = 10_000_000  # a config or checkpoint metadata file is far smaller
TEMP_SUFFIX = ".tmp"  # every temporary file is ".NAME.XXXXXXXX.tmp" beside its target

class _Deferral:
    depth = 0
    pending: int | None = None
    received: int | None = None  # a stopping signal this command's handler saw (note_signal)


_deferral = _Deferral()


def note_signal(signum: int | None) -> None:
    """For a signal handler: remember that ``signum`` arrived (None: forget), so that a
    results folder is not committed after it even if the handler's exception was lost (Python
    prints and drops an exception raised inside a finalizer, where a handler can run)."""
    _deferral.received = signum


def signal_received() -> int | None:
    """The stopping signal noted since the command began, or None."""
    return _deferral.received


def defer_signal(signum: int) -> bool:
    """For a signal handler: True (and the signal kept for later) while a
    :func:`signals_deferred` block runs; the block's end calls the handler again."""
    if _deferral.depth > 0:
        _deferral.pending = _deferral.pending or signum
        return True
    return False


class signals_deferred:  # noqa: N801 - used as a function: ``with signals_deferred():``
    """A block during which a signal handler that asks :func:`defer_signal` waits: a
    temporary file is created and known to its cleanup before a signal can interrupt; a
    signal that arrived meanwhile is handled (its handler called) when the block ends.

    A class, not a generator: a generator-based context manager can be interrupted after its
    ``yield`` and before the ``with`` body starts, and then its exit never runs. (Blocking
    the signal with ``pthread_sigmask`` is not enough either: another thread may receive it,
    and Python runs the handler in the main thread regardless.)"""

    def __enter__(self) -> None:
        _deferral.depth += 1

    def __exit__(self, *exc) -> None:
        _deferral.depth -= 1
        if _deferral.depth == 0 and _deferral.pending is not None:
            signum, _deferral.pending = _deferral.pending, None
            handler = signal.getsignal(signum)
            if callable(handler):
                handler(signum, None)  # raises (KeyboardInterrupt and the like)


def write_failed(path: Path | str, exc: OSError) -> OutputError:
    """The one-line error for a write of ``path`` that failed with ``exc``."""
    return OutputError(f"cannot write {cut(path)}: {exc.strerror or exc}")


def temp_path(path: Path | str, suffix: str = TEMP_SUFFIX) -> tuple[Path, int]:
    """A new temporary file beside ``path`` (hidden: ``.NAME.XXXXXXXX`` + suffix, the usual
    permissions under the umask) and its open descriptor. Call inside
    :func:`signals_deferred` and remove it on any failure."""
    path = Path(path)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{suffix}"
        try:
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue


def publish(tmp: Path, path: Path | str) -> None:
    """Give a complete, synced temporary file its final name."""
    os.replace(tmp, path)


class atomic_writer:  # noqa: N801 - used as a function: ``with atomic_writer(p) as fh:``
    """A file object to write ``path`` through: a temporary file, synced and renamed over
    ``path`` when the body ends without an exception; removed on any exception (signals
    included). A failed write raises OutputError naming ``path``. (A class rather than a
    generator, see :class:`signals_deferred`.)"""

    def __init__(self, path: Path | str, text: bool = False) -> None:
        self.path, self.text = Path(path), text
        self.tmp: Path | None = None
        self.fh = None

    def __enter__(self):
        try:
            with signals_deferred():
                self.tmp, fd = temp_path(self.path)
                kwargs = {"encoding": "utf-8", "newline": ""} if self.text else {}
                self.fh = os.fdopen(fd, "w" if self.text else "wb", **kwargs)
        except BaseException as exc:
            self._discard()
            if isinstance(exc, OSError):
                raise write_failed(self.path, exc) from None
            raise
        return self.fh

    def __exit__(self, typ, exc, tb) -> bool:
        try:
            if typ is None:
                self.fh.flush()
                os.fsync(self.fh.fileno())
                self.fh.close()
                publish(self.tmp, self.path)
                self.tmp = None
        except OSError as err:
            raise write_failed(self.path, err) from None
        finally:
            self._discard()
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise write_failed(self.path, exc) from None
        return False

    def _discard(self) -> None:
        if self.fh is not None:
            try:
                self.fh.close()
            except OSError:
                pass
        if self.tmp is not None:
            self.tmp.unlink(missing_ok=True)
            self.tmp = None


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    """Write to a temporary file in the same folder, then rename over ``path``."""
    with atomic_writer(path) as fh:
        fh.write(data)


def atomic_write_text(path: Path | str, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: Path | str, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_jsonable) + "\n")


def _jsonable(x):
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def atomic_savefig(fig, path: Path | str, **kwargs) -> None:
    """Save a matplotlib figure atomically (format from the suffix)."""
    import io

    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip("."), **kwargs)
    atomic_write_bytes(path, buf.getvalue())


# -- reading user files -----------------------------------------------------------------------
def input_file(path: Path | str, what: str = "file", error: type[UserError] = UserError,
               max_bytes: int | None = None) -> Path:
    """``path`` if it names a readable regular file, else ``error`` naming the file and the
    problem (not found, a folder, a device or pipe, a name too long, larger than
    ``max_bytes``)."""
    path = Path(path)
    shown = cut(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise error(f"{shown}: {what} not found") from None
    except OSError as exc:  # ENAMETOOLONG, ENOTDIR, ELOOP, EACCES, ...
        raise error(f"{shown}: cannot read the {what}: {exc.strerror or exc}") from None
    except ValueError:  # an embedded NUL byte
        raise error(f"{shown}: a path cannot hold a NUL byte") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{shown}: a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):  # a device or a pipe (/dev/zero would never end)
        raise error(f"{shown}: not a regular file; a {what} must be one")
    if max_bytes is not None and st.st_size > max_bytes:
        raise error(f"{shown}: larger than {max_bytes / 1e6:g} MB; not a {what}")
    return path


def read_json(path: Path | str, error: type[UserError] = UserError, what: str = "JSON file",
              invalid: str = "not valid JSON", max_bytes: int = MAX_JSON_BYTES):
    """A JSON file's value; every problem is one ``error`` naming the file: missing, a
    folder, too large, not UTF-8 (a byte-order mark is fine), bad JSON, a key twice in one
    object, nested too deeply, an integer of more than 4300 digits."""
    path = input_file(path, what, error, max_bytes)
    shown = cut(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{shown}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None

    def no_duplicates(pairs):
        keys = [k for k, _ in pairs]
        dup = next((k for k in keys if keys.count(k) > 1), None)
        if dup is not None:
            raise error(f"{shown}: the key {short(dup)} appears twice in one object")
        return dict(pairs)

    try:
        return json.loads(text, object_pairs_hook=no_duplicates)
    except json.JSONDecodeError as exc:
        raise error(f"{shown}: {invalid}: {exc.msg} at line {exc.lineno} column "
                    f"{exc.colno}") from None
    except RecursionError:
        raise error(f"{shown}: nested too deeply to be a {what}") from None
    except UserError:
        raise
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise error(f"{shown}: {str(exc).splitlines()[0]}") from None


def npz_problem(source, max_bytes: int) -> str | None:
    """Why an npz (a path or a binary file object) must not be loaded, or None: arrays that
    would expand beyond ``max_bytes`` (the sizes its zip directory declares), or an array
    whose ``.npy`` header declares a shape larger than its data (numpy allocates the declared
    shape before reading). Read before anything is decompressed beyond each header."""
    import math
    import zipfile

    import numpy as np

    fmt = np.lib.format
    try:
        with zipfile.ZipFile(source) as zf:
            infos = zf.infolist()
            total = sum(i.file_size for i in infos)
            if total > max_bytes:
                return (f"its arrays would expand to {total / 1e6:,.0f} MB; the limit is "
                        f"{max_bytes / 1e6:g} MB")
            for info in infos:
                with zf.open(info) as fh:
                    version = fmt.read_magic(fh)
                    read = {(1, 0): fmt.read_array_header_1_0,
                            (2, 0): fmt.read_array_header_2_0}.get(version)
                    if read is None:
                        return f"{short(info.filename)}: .npy version {version} is not read here"
                    shape, _, dtype = read(fh)
                need = math.prod(int(d) for d in shape) * dtype.itemsize
                if need > info.file_size:
                    return (f"{short(info.filename)} declares shape {short(shape)} ({need:,} "
                            f"bytes) in {info.file_size:,} bytes of data")
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, TypeError) as exc:
        return f"not a readable npz ({type(exc).__name__})"
    return None


def available_cores() -> int:
    """The CPU cores this process may run on (the default of every --jobs and --threads)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


REPO_ROOT = Path(__file__).resolve().parents[1]
_PACKAGES = ("armsim", "mujoco", "numpy", "torch", "control", "scipy", "matplotlib", "imageio",
             "imageio-ffmpeg")


def git_commit() -> str:
    """The repository's HEAD commit (with '-dirty' if the tree has changes), or 'unknown'."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                              text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO_ROOT, capture_output=True, text=True, timeout=5).stdout
        return head + ("-dirty" if dirty.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict:
    """Python, the platform and the versions of the packages armsim runs on."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance() -> dict:
    """When, with what and from which commit: the head of every manifest and checkpoint."""
    import datetime as dt

    return {"created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "git_commit": git_commit(), "versions": versions()}
