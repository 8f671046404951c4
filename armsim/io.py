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
import signal
import stat
import tempfile
from pathlib import Path

from armsim.errors import OutputError, UserError, cut, short

_UMASK = os.umask(0)
os.umask(_UMASK)
MAX_JSON_BYTES = 10_000_000  # a config or checkpoint metadata file is far smaller
TEMP_SUFFIX = ".tmp"  # every temporary file is ".NAME.XXXXXXXX.tmp" beside its target

_written: list[Path] | None = None  # final paths written while tracking is on (run_main)


def track_writes(on: bool) -> list[Path]:
    """Start (``on``) or stop recording the final path of every file written; returns the
    paths recorded so far (``run_main`` removes them when a run fails part-way)."""
    global _written
    done = list(_written or ())
    _written = [] if on else None
    return done


def written() -> list[Path]:
    """The files written since :func:`track_writes` was turned on."""
    return list(_written or ())


def _record(path: Path) -> None:
    if _written is not None:
        _written.append(path)


class _Deferral:
    depth = 0
    pending: int | None = None


_deferral = _Deferral()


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
    """A new temporary file beside ``path`` (hidden: ``.NAME.XXXXXXXX`` + suffix) and its
    open descriptor. Call inside :func:`signals_deferred` and remove it on any failure."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    return Path(tmp), fd


def publish(tmp: Path, path: Path | str) -> None:
    """Give a complete, synced temporary file its final name (the usual permissions)."""
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600
    os.replace(tmp, path)
    _record(Path(path))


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


def available_cores() -> int:
    """The CPU cores this process may run on (the default of every --jobs and --threads)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
