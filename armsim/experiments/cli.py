"""Shared command-line plumbing: one-line errors, exit codes, signals and results folders,
the same for every script (``run_main``, ``output_dir``).

Exit codes: 0 done; 1 a failure (a diverged simulation, a full disk, a file that could not be
written completely, out of memory), with nothing partial left; 2 bad input (a flag, config
value or file), nothing simulated or written; 130 Ctrl-C (SIGINT), 143 SIGTERM, finished files
kept and no temporary file left. Always one line on stderr, never a traceback for any of
these (a programming error keeps its traceback, so a bug stays visible).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import errno
import fcntl
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from armsim import io as _io
from armsim.errors import DivergenceError, OutputError, TrainingError, UserError, cut, short
from armsim.io import available_cores  # noqa: F401 (the CLIs' default --jobs/--threads)

MAX_MESSAGE = 2000  # characters of an error line; a long value inside is cut to its start
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
MARKER = ".armsim-run.json"  # in every results folder: which script writes it, and its lock
MUJOCO_GL_VALUES = ("", "egl", "osmesa", "glfw", "glx", "enable", "enabled", "on", "true",
                    "1", "disable", "disabled", "off", "false", "0")


def one_line(message: str) -> str:
    """``message`` on one line, each run of over 300 non-blank characters (a huge value) cut,
    and at most ``MAX_MESSAGE`` characters in all."""
    text = " ".join(str(message).split())
    text = re.sub(r"\S{301,}", lambda m: cut(m.group(0), 60), text)
    return cut(text, MAX_MESSAGE)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``prog: error: ...``) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see --help)\n")


def number(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
           integer: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in a range; the message names the range."""

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{short(text)} is not {kind}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{short(text)} must be finite")
        if (value <= low if low_open else value < low) or value > high:
            lo = "(" if low_open else "["
            raise argparse.ArgumentTypeError(f"{cut(text, 60)} is outside {lo}{low:g}, "
                                             f"{high:g}]")
        return value

    parse.__name__ = "integer" if integer else "number"
    return parse


def path_problem(path: Path | str) -> str | None:
    """Why ``path`` can never name a file here (a NUL byte, a name or path too long), or
    None."""
    text = str(path)
    if "\0" in text:
        return "a path cannot hold a NUL byte"
    try:
        name_max = os.pathconf("/", "PC_NAME_MAX")
        path_max = os.pathconf("/", "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    if len(os.fsencode(text)) >= path_max:
        return f"the path is {len(text)} characters long (the limit is {path_max - 1} bytes)"
    long = [p for p in Path(text).parts if len(os.fsencode(p)) > name_max]
    if long:
        return (f"the name {cut(long[0], 40)} is {len(long[0])} characters long (the limit "
                f"is {name_max} bytes)")
    return None


def path_arg(text: str) -> Path:
    """An argparse type for a file or folder path (refuses what no file system takes)."""
    problem = path_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{cut(text, 60)}: {problem}")
    return Path(text)


def writable_dir(path: Path) -> Path:
    """Create ``path`` (and parents) and check that a file can be written there."""
    problem = path_problem(path)
    if problem:
        raise UserError(f"output folder {cut(path)}: {problem}")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with _io.signals_deferred():  # made and removed before a signal can cut in
            tmp, fd = _io.temp_path(path / "write-test")
            os.close(fd)
            tmp.unlink()
    except OSError as exc:
        raise UserError(f"output folder {cut(path)} is not writable: {exc.strerror or exc}"
                        ) from None
    return path


# -- run_main: exit codes, signals, cleanup ------------------------------------------------
class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (raised by the handlers ``run_main`` installs, so the same
    cleanup runs for both: ``except KeyboardInterrupt`` catches it)."""

    def __init__(self, signum: int) -> None:
        super().__init__()
        self.signum = signum


@dataclass
class _Claim:
    """A results folder this run writes: it holds the folder's lock while the run lasts."""

    path: Path
    created: bool  # the folder did not exist before this run
    lock_fd: int | None
    keep: bool  # a resumable folder: what was written stays after a failure


class _State:
    prog = "armsim"
    signum: int | None = None
    signal_time = 0.0
    closing = False
    claims: list[_Claim] = []


_state = _State()
REPEAT_GRACE_S = 10.0  # a repeated signal within this of the first is ignored (cleaning up)


def _on_signal(signum, frame) -> None:
    if _io.defer_signal(signum):  # a temporary file is being made: handled when it is known
        return
    if _state.closing:  # run_main is reporting and cleaning up: note it, finish the cleanup
        _state.signum = _state.signum or signum
        return
    if _state.signum is not None and time.monotonic() - _state.signal_time < REPEAT_GRACE_S:
        return  # the first one is being handled: let its cleanup finish
    _state.signum, _state.signal_time = signum, time.monotonic()
    raise Interrupted(signum)


def received_signal() -> int | None:
    """The signal (SIGINT or SIGTERM) this run was stopped by, if any."""
    return _state.signum


class _QuietPipe:
    """stdout that goes quiet when its reader has gone (``| head``): the run still finishes
    and writes its files, and no BrokenPipeError ends it."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def _drop(self) -> None:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, self._stream.fileno())
            finally:
                os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._drop()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._drop()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def check_environment() -> None:
    """Environment variables armsim reads, checked before any work (``MUJOCO_GL``)."""
    gl = os.environ.get("MUJOCO_GL", "")
    if gl.strip().lower() not in MUJOCO_GL_VALUES:
        raise UserError(f"MUJOCO_GL={short(gl)} is not a rendering backend MuJoCo knows; use "
                        f"egl (the default), osmesa or glfw, or leave it unset")


def run_main(main: Callable[[list[str] | None], int], prog: str,
             argv: list[str] | None = None) -> None:
    """Run ``main`` as a script: every outcome is one line on stderr and an exit code (see
    the module docstring). A failure removes what the run wrote into its results folders
    (a folder it created goes entirely; a resumable sweep keeps its finished points); a
    signal keeps finished files. SIGTERM is handled as SIGINT is; SIGXFSZ (a file-size limit)
    is ignored, so the write fails and is reported instead of killing the process."""
    _state.prog, _state.signum, _state.claims, _state.closing = prog, None, [], False
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, _on_signal)
        if hasattr(signal, "SIGXFSZ"):
            handlers[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    stdout = sys.stdout
    sys.stdout = quiet = _QuietPipe(stdout)
    _io.track_writes(True)
    failed: str | None = None  # the message of a failure
    try:
        try:
            check_environment()
            code = main(argv)
            if _state.signum is not None:  # swallowed on its way (raised in a finalizer)
                raise Interrupted(_state.signum)
        except KeyboardInterrupt:
            raise
        except BaseException:
            if _state.signum is not None:  # an error caused by the signal: report the signal
                raise Interrupted(_state.signum) from None
            raise
    except KeyboardInterrupt as exc:  # a script may raise one with a message of its own
        _state.closing = True
        signum = _state.signum or getattr(exc, "signum", None) or signal.SIGINT
        default = ("terminated (SIGTERM)" if signum == signal.SIGTERM else "interrupted") + \
            "; finished results are kept"
        message = str(exc) if str(exc) else default
        if signum == signal.SIGTERM and str(exc):
            message = message.replace("interrupted", "terminated (SIGTERM)", 1)
        _say(prog, message, error=False)
        code = 128 + int(signum)
        _discard_empty()
    except UserError as exc:
        _state.closing = True
        failed, code = str(exc), 2
    except (DivergenceError, OutputError, TrainingError) as exc:
        _state.closing = True
        failed, code = str(exc), 1
    except MemoryError:
        _state.closing = True
        failed, code = "out of memory; shorten the run (--duration) or use fewer arms", 1
    except OSError as exc:  # a file that could not be read or written
        _state.closing = True
        where = f"{cut(exc.filename)}: " if getattr(exc, "filename", None) else ""
        failed, code = f"{where}{exc.strerror or exc}", 1
    finally:
        _state.closing = True  # a signal now is noted, not raised: the cleanup runs to its end
        quiet.flush()  # while a closed pipe is still quieted (else exit status 120)
        sys.stdout = stdout
        try:
            if failed is not None:
                removed = _discard_partial()
                _say(prog, failed + ("; the files this run had written were removed"
                                     if removed else ""))
        finally:
            _release_claims()
            _io.track_writes(False)
            for sig, old in handlers.items():
                signal.signal(sig, old)
    sys.exit(code)


def _say(prog: str, message: str, error: bool = True) -> None:
    try:
        print(f"{prog}: {'error: ' if error else ''}{one_line(message)}", file=sys.stderr)
    except (BrokenPipeError, ValueError):
        pass


def _discard_partial() -> int:
    """After a failure: remove the files this run wrote (none under a resumable folder), a
    results folder it created, and its marker in a folder that is empty again. Returns the
    number of files removed."""
    written = _io.written()
    keep = [c.path.resolve() for c in _state.claims if c.keep]
    removed = 0
    for path in dict.fromkeys(written):
        try:
            real = path.resolve()
            if not any(real.is_relative_to(k) for k in keep) and path.exists():
                path.unlink()
                removed += 1
        except OSError:
            pass
    for c in _state.claims:
        if c.keep:
            continue
        try:
            if c.created:
                shutil.rmtree(c.path, ignore_errors=True)
            elif [e.name for e in c.path.iterdir()] == [MARKER]:
                (c.path / MARKER).unlink(missing_ok=True)
        except OSError:
            pass
    return removed


def _discard_empty() -> None:
    """After a signal: a results folder that holds nothing but its marker goes (a folder
    this run created), or loses the marker (one that was empty before)."""
    for c in _state.claims:
        try:
            if [e.name for e in c.path.iterdir()] == [MARKER]:
                (c.path / MARKER).unlink(missing_ok=True)
                if c.created:
                    c.path.rmdir()
        except OSError:
            pass


def _release_claims() -> None:
    for c in _state.claims:
        if c.lock_fd is not None:
            try:
                os.close(c.lock_fd)
            except OSError:
                pass
    _state.claims = []


# -- results folders --------------------------------------------------------------------------
def output_dir(path: Path | None, prefix: str, overwrite: bool = False, *,
               resume: Callable[[dict | None, Path], bool] | None = None) -> Path:
    """The results folder of this run, locked for it until the run ends: ``path``, or a new
    timestamped folder under ``runs/``.

    Rules (checked in this order; call it only after every flag has been checked):

    * a file, or a symbolic link with ``overwrite``, is refused;
    * a folder another live run writes (its lock is held) is refused;
    * a folder that holds files is refused, unless ``overwrite``: then, if an armsim run wrote
      it (its marker, or an armsim manifest.json), everything in it is removed first (a
      folder armsim did not write is never emptied); or unless ``resume(marker, path)`` says
      it is this script's own to continue (a sweep; it may raise a UserError of its own).
      A resumable folder keeps what was written when the run fails.

    The folder gets a marker file (``.armsim-run.json``: script, process, start time) that
    names its writer and carries the lock.
    """
    from armsim.experiments.results import new_run_dir

    if path is not None:
        check_output_dir(path, overwrite, full_ok=resume is not None)
    with _io.signals_deferred():  # a folder made here is claimed (and known) before a signal
        if path is None:
            try:
                path = new_run_dir("runs", prefix=prefix)
            except OSError as exc:
                raise UserError(f"cannot create a results folder under runs/: "
                                f"{exc.strerror or exc}; pass --out DIR") from None
            return _claim(path, created=True, overwrite=False, resume=None)
        created = not path.exists()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"output folder {cut(path)} is not writable: "
                            f"{exc.strerror or exc}") from None
        return _claim(path, created, overwrite, resume)


def own_folder(legacy: str) -> Callable[[dict | None, Path], bool]:
    """A ``resume`` rule for :func:`output_dir`: a folder this script wrote is continued; one
    holding another script's results is refused (``legacy``: a file only this script writes,
    for a folder from before the marker)."""

    def resume(marker: dict | None, path: Path) -> bool:
        if marker and marker.get("script") == _state.prog:
            return True
        if marker is None and (path / legacy).is_file():
            return True
        what = (f"the results of {cut(marker.get('script', 'another script'), 60)}"
                if marker else "files that are not this script's")
        raise UserError(f"output folder {cut(path)} holds {what}; choose another --out (or "
                        f"pass --overwrite to replace them)")

    return resume


def check_output_dir(path: Path, overwrite: bool = False, full_ok: bool = False) -> None:
    """The rules of :func:`output_dir` that need no lock, without creating anything
    (``full_ok``: a folder holding files is left to the resume rule)."""
    problem = path_problem(path)
    if problem:
        raise UserError(f"output folder {cut(path)}: {problem}")
    if overwrite and path.is_symlink():
        raise UserError(f"output folder {cut(path)} is a symbolic link; --overwrite never "
                        f"empties a folder through a link: give the folder itself")
    if path.exists() and not path.is_dir():
        raise UserError(f"output folder {cut(path)} is a file; choose another --out")
    if path.is_dir() and not (overwrite or full_ok) and _entries(path) and not _is_locked(path):
        raise UserError(f"output folder {cut(path)} already holds files; pass --overwrite to "
                        f"replace them, or choose another --out")


def _entries(path: Path) -> list[Path]:
    try:
        return [e for e in path.iterdir() if e.name != MARKER]
    except OSError as exc:
        raise UserError(f"output folder {cut(path)} cannot be read: {exc.strerror or exc}"
                        ) from None


def read_marker(path: Path) -> dict | None:
    """The marker of a results folder (which script wrote it), or None."""
    try:
        data = json.loads((path / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _is_locked(path: Path) -> bool:
    try:
        fd = os.open(path / MARKER, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except OSError as exc:
        return exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
    finally:
        os.close(fd)


def is_armsim_folder(path: Path) -> bool:
    """A results folder some armsim run wrote: its marker, or a manifest.json of ours."""
    return (path / MARKER).is_file() or _armsim_manifest(path)


def _armsim_manifest(path: Path) -> bool:
    try:
        man = json.loads((path / "manifest.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(man, dict) and {"created_utc", "git_commit", "versions"} <= set(man)


def _claim(path: Path, created: bool, overwrite: bool,
           resume: Callable[[dict | None, Path], bool] | None) -> Path:
    """Lock ``path`` for this run and apply the rules of :func:`output_dir`."""
    fd, made_marker = None, False
    marker_path = path / MARKER
    try:
        previous = read_marker(path)
        with _io.signals_deferred():
            try:
                fd = os.open(marker_path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW,
                             0o666)
                made_marker = True
            except FileExistsError:
                fd = os.open(marker_path, os.O_RDWR | os.O_NOFOLLOW)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                who = (f" ({previous.get('script', '?')}, process {previous.get('pid', '?')}, "
                       f"since {previous.get('started_utc', '?')})") if previous else ""
                raise UserError(f"output folder {cut(path)} is being written by another "
                                f"run{who}; wait for it to finish, or choose another --out"
                                ) from None
            # a file system without locks (some network mounts): go on without one
        entries = _entries(path)
        if entries and not overwrite and not (resume is not None and resume(previous, path)):
            raise UserError(f"output folder {cut(path)} already holds files; pass "
                            f"--overwrite to replace them, or choose another --out")
        if entries and overwrite:
            if made_marker and not _armsim_manifest(path):  # no marker before this run
                raise UserError(f"output folder {cut(path)} holds files that no armsim run "
                                f"wrote (no {MARKER} or manifest.json); --overwrite only "
                                f"replaces an armsim results folder: empty it yourself or "
                                f"choose another --out")
            for e in entries:
                if e.is_dir() and not e.is_symlink():
                    shutil.rmtree(e)
                else:
                    e.unlink()
        marker = {"script": _state.prog, "pid": os.getpid(),
                  "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(marker) + "\n").encode(), 0)
    except BaseException as exc:
        if fd is not None:
            os.close(fd)
        if created:
            shutil.rmtree(path, ignore_errors=True)
        elif made_marker:
            marker_path.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            kind = OutputError if exc.errno in DISK_FULL else UserError
            raise kind(f"output folder {cut(path)}: {exc.strerror or exc}") from None
        raise
    _state.claims.append(_Claim(path, created, fd, keep=resume is not None))
    return path


def fault_flag(kind: str) -> Callable[[str], object]:
    """An argparse type for one fault in its command-line form (``armsim.faults.FLAG_FORMS``)."""
    from armsim.faults import parse_fault_flag
    from armsim.params import ParamError

    def parse(text: str):
        try:
            return parse_fault_flag(kind, text)
        except ParamError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = kind
    return parse


def payload_change(text: str) -> tuple[float, float]:
    """An argparse type for ``T:KG`` (a payload change at T s to KG kg)."""
    try:
        t, kg = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T:KG, e.g. 3:1.5, got {text!r}") from None
    if not (math.isfinite(t) and math.isfinite(kg) and 0 <= t <= 1e5 and 0 <= kg <= 100):
        raise argparse.ArgumentTypeError(f"{text!r}: need T in [0, 1e5] s and KG in [0, 100]")
    return t, kg


FAULT_FLAGS = {"--noise-burst": "sensor_noise", "--encoder-dropout": "encoder_dropout",
               "--supply-sag": "supply_sag", "--torque-impulse": "torque_impulse"}


def add_fault_args(p: argparse.ArgumentParser, payload: bool = True,
                   title: str = "plant faults (each repeatable; times in s from the start)"
                   ) -> None:
    """Flags for the faults of ``armsim.faults``; :func:`faults_from_args` collects them."""
    from armsim.faults import FLAG_FORMS

    g = p.add_argument_group(title)
    helps = {"sensor_noise": "extra Gaussian angle noise of STD rad for DUR s from T",
             "encoder_dropout": "encoder readings dropped for DUR s from T: the controller sees "
                                "the last good reading (or RAD, a frozen reading)",
             "supply_sag": "supply voltage drops to V volts for DUR s from T",
             "torque_impulse": "external torque of NM N*m on the link for DUR s from T"}
    for flag, kind in FAULT_FLAGS.items():
        form = FLAG_FORMS[kind][0].split(" (")[0]
        g.add_argument(flag, type=fault_flag(kind), action="append", default=None,
                       metavar=form.split(" or ")[0], help=f"{helps[kind]}; {form}")
    if payload:
        g.add_argument("--payload-change", type=payload_change, action="append", default=None,
                       metavar="T:KG", help="the payload becomes KG kg at T s, e.g. 3:1.5")


def faults_from_args(args: argparse.Namespace, payload: bool = True):
    """The ``armsim.faults.Faults`` of the flags of :func:`add_fault_args` (with ``payload``,
    the ``--payload-change`` flags too, where the parser has them)."""
    from armsim.faults import Faults, PayloadChange

    events = [f for flag in FAULT_FLAGS for f in getattr(args, flag[2:].replace("-", "_")) or ()]
    if payload:
        events += [PayloadChange(t, kg) for t, kg in getattr(args, "payload_change", None) or ()]
    return Faults(tuple(events))


def args_for_manifest(args: argparse.Namespace) -> dict:
    """``vars(args)`` with faults as dicts and paths as strings (JSON-ready)."""
    from dataclasses import asdict, is_dataclass

    def plain(v):
        if is_dataclass(v):
            return {"kind": getattr(v, "kind", type(v).__name__), **asdict(v)}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return str(v) if isinstance(v, Path) else v

    return {k: plain(v) for k, v in vars(args).items()}


def check_fault_flags(args: argparse.Namespace, duration_s: float, supply_v: float,
                      run: str = "--duration") -> None:
    """Each fault flag must start inside the run and a sag stay within the supply; the
    message names the flag (``run`` names what sets the duration)."""
    from armsim.faults import Faults
    from armsim.params import ParamError

    for flag in FAULT_FLAGS:
        for f in getattr(args, flag[2:].replace("-", "_")) or ():
            if not f.start_s < duration_s:
                raise UserError(f"{flag} starts at {f.start_s:g} s, after the run ends "
                                f"({duration_s:g} s, {run}); allowed: [0, {duration_s:g}) s")
            try:
                Faults((f,)).schedule(2, duration_s / 2, 1, supply_v)
            except ParamError as exc:
                raise UserError(f"{flag}: {exc}") from None
    for t, kg in getattr(args, "payload_change", None) or ():
        if not t < duration_s:
            raise UserError(f"--payload-change {t:g}:{kg:g} is at {t:g} s, after the run ends "
                            f"({duration_s:g} s, {run}); allowed: [0, {duration_s:g}) s")


def add_output_args(p: argparse.ArgumentParser, video: bool = True) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--out", type=path_arg, metavar="DIR",
                   help="results folder (default: a new timestamped folder under runs/)")
    g.add_argument("--overwrite", action="store_true",
                   help="allow --out to be a folder that already holds results")
    if video:
        g.add_argument("--no-video", action="store_true", help="skip the MP4")
        g.add_argument("--fps", type=number(1, 240), default=30.0, help="video frames/s (30)")
        g.add_argument("--width", type=number(16, 1920, integer=True), default=640,
                       help="video width, px (640)")
        g.add_argument("--height", type=number(16, 1080, integer=True), default=480,
                       help="video height, px (480)")
        g.add_argument("--live-plot", action="store_true",
                       help="add a strip under each view with the angle and the reference over "
                            "the last 4 s (off by default)")


def controller_name(text: str) -> str:
    """An argparse type: a registered controller name or an entry point ``module:Class``."""
    from armsim.experiments import registry

    try:
        registry.spec(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def controller_choice(text: str) -> str:
    """An argparse type: a controller name or entry point (:func:`controller_name`), or a
    gains file (a path ``*.json`` or a shipped name such as ``pid-tuned``), read and checked."""
    from armsim.experiments import gains

    try:
        if gains.lookup(text) is not None:
            return text
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return controller_name(text)


def gains_file(text: str) -> str:
    """An argparse type: a gains file (a path, or a shipped name), read and checked."""
    from armsim.experiments import gains

    path = gains.path_of(text)
    if path is None:
        path = Path(text)
    try:
        gains.read(path)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return str(path) if text not in gains.shipped() else text


def add_comparison_args(p: argparse.ArgumentParser) -> None:
    """The flags every controller-comparison script shares."""
    p.add_argument("--controllers", nargs="+", type=controller_choice, default=["pid", "ann-mrc"],
                   metavar="NAME",
                   help="controllers to compare, in this order: registered names, entry "
                        "points 'module:Class' / 'file.py:Class', or gains files (a path, or a "
                        "shipped name such as pid-tuned) (default: pid ann-mrc)")
    p.add_argument("--gains", nargs="+", type=gains_file, default=[], metavar="FILE",
                   help="gains files (scripts/tune_pid.py) to compare after --controllers")
    p.add_argument("--config", type=path_arg,
                   help="JSON experiment config (see run_arm.py --help)")
    p.add_argument("--checkpoint", type=path_arg,
                   help="a checkpoint for the controllers that read its format (ann or "
                        "ann-mrc; default: each one's shipped checkpoint)")


def comparison_controllers(args: argparse.Namespace) -> list[str]:
    """--controllers then --gains, each once."""
    return list(dict.fromkeys(list(args.controllers) + list(getattr(args, "gains", []) or [])))


OUTPUT_FLAGS = ("--out", "--overwrite", "--quiet")


def command_line(script: str, argv: list[str], drop: tuple[str, ...] = OUTPUT_FLAGS) -> str:
    """``python scripts/SCRIPT ARGS`` without the flags in ``drop`` (and the value of
    ``--out``): the command that regenerates a result, wherever it is written."""
    import shlex

    kept, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        flag = a.split("=", 1)[0]
        if flag in drop:
            skip = flag == "--out" and "=" not in a
            continue
        kept.append(a)
    return " ".join(["python", f"scripts/{script}", *map(shlex.quote, kept)])
