"""Results folders that are complete or absent, manifests (configuration, versions, git
commit) and tables.

A command writes its results into a hidden temporary sibling of the folder it was asked for
(``.NAME.partial``) and renames it into place when everything is written
(:class:`ResultsFolder`), so a signal, a crash or a full disk never leaves a folder that looks
like a result. ``--overwrite`` replaces an earlier armsim results folder (one with a
``manifest.json``) only at that moment; a folder of other files is never touched. A resumable
command (the sweep) keeps its temporary folder when it stops and continues it when run
again with the same settings.
"""

from __future__ import annotations

import datetime as _dt
import errno
import glob
import os
import re
import shutil
import sys
import time
import uuid
from pathlib import Path

from armsim.errors import OutputError, UserError, cut
from armsim.io import (
    atomic_write_json,
    atomic_write_text,
    provenance,
    read_json,
    signal_received,
    signals_deferred,
)
from armsim.metrics import format_cell

PARTIAL = ".partial"
MARKER = ".armsim-partial"  # written first into every temporary folder: only those are removed
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
HOLD_ENV = "ARMSIM_HOLD_AT"  # tests: stop at this stage until a signal comes
HOLD_S = 600.0


def path_problem(path: Path | str) -> str | None:
    """Why ``path`` can never name a file here (a NUL byte, a name or path too long)."""
    text = str(path)
    if "\0" in text:
        return "a path cannot hold a NUL byte"
    if len(os.fsencode(text)) >= 4096:
        return f"the path is {len(text)} characters long (the limit is 4095 bytes)"
    long = [p for p in Path(text).parts if len(os.fsencode(p)) > 255]
    if long:
        return f"the name {cut(long[0], 40)} is {len(long[0])} characters long (the limit is " \
               f"255 bytes)"
    return None


def is_results_folder(path: Path) -> bool:
    """An armsim results folder: it holds the manifest.json armsim writes."""
    try:
        man = read_json(path / "manifest.json", what="manifest")
    except UserError:  # missing, not JSON, not UTF-8, nested too deeply
        return False
    return isinstance(man, dict) and "git_commit" in man


def stage(name: str) -> None:
    """A stage of a command's work, for the signal tests: with ``ARMSIM_HOLD_AT=name`` in the
    environment the command says so on stderr and waits there to be stopped."""
    if os.environ.get(HOLD_ENV) == name:
        print(f"armsim: holding at {name}", file=sys.stderr, flush=True)
        time.sleep(HOLD_S)


class ResultsFolder:
    """The folder a command's results go to (module docstring). Use as a context manager:
    write into ``path`` (the temporary folder); a clean exit renames it to ``final``; an
    exception removes it (a resumable folder is kept).

    Args:
        out: the folder asked for (``--out``); None: a new timestamped folder under
            ``runs/`` named ``PREFIX<time>``.
        prefix: see ``out``.
        overwrite: replace an earlier armsim results folder at ``out``.
        resume: one temporary folder per ``out`` (``.NAME.partial``), continued when the
            command is run again; otherwise each run has its own
            (``.NAME.partial-PID-XXXX``), so two runs into one folder never mix their files.

    Raises:
        UserError: ``out`` is a file, a link to be overwritten, a folder of other files, or
            already holds results (without ``overwrite``).
        OutputError: the temporary folder cannot be made (a full disk).
    """

    def __init__(self, out: Path | None, prefix: str, overwrite: bool = False,
                 resume: bool = False) -> None:
        if out is None:
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            out, k = Path("runs") / f"{prefix}{stamp}", 1
            while out.exists():
                out, k = Path("runs") / f"{prefix}{stamp}-{k}", k + 1
        problem = path_problem(out)
        if problem:
            raise UserError(f"output folder {cut(out)}: {problem}")
        if out.is_symlink() and overwrite:
            raise UserError(f"output folder {cut(out)} is a symbolic link; --overwrite never "
                            f"replaces a folder through a link: give the folder itself")
        if out.is_symlink():  # the final rename cannot put a folder where a link is
            raise UserError(f"output folder {cut(out)} is a symbolic link"
                            f"{'' if out.exists() else ' to nothing'}; results are never "
                            f"written through a link: give the folder itself")
        if out.exists() and not out.is_dir():
            raise UserError(f"output folder {cut(out)} is a file; choose another --out")
        if out.is_dir() and any(out.iterdir()):
            if not overwrite:
                raise UserError(f"output folder {cut(out)} already holds files; pass "
                                f"--overwrite to replace them, or choose another --out")
            if not is_results_folder(out):
                raise UserError(f"output folder {cut(out)} holds files that no armsim run "
                                f"wrote (no manifest.json); --overwrite only replaces an "
                                f"armsim results folder: empty it yourself or choose another "
                                f"--out")
        self.final, self.resume, self.overwrite = out, resume, overwrite
        stem = partial_stem(out.name)
        self.path = out.parent / (stem if resume else
                                  f"{stem}-{os.getpid()}-{uuid.uuid4().hex[:6]}")
        if resume and self.path.exists() and not _ours(self.path):
            raise UserError(f"{cut(self.path)} exists and no armsim run made it (no {MARKER} "
                            f"in it); move it away to write {cut(out)}")
        try:
            _remove_stale(out.parent, stem)
            if resume and overwrite and self.path.exists():
                shutil.rmtree(self.path)  # --overwrite: start afresh
            self.path.mkdir(parents=True, exist_ok=resume)
            (self.path / MARKER).write_text(f"{os.getpid()}\n")
        except OSError as exc:
            kind = OutputError if exc.errno in DISK_FULL else UserError
            raise kind(f"output folder {cut(out)} is not writable: {exc.strerror or exc}"
                       ) from None

    def __enter__(self) -> ResultsFolder:
        return self

    def __exit__(self, typ, exc, tb) -> bool:
        if typ is None:
            try:
                self.commit()
            except BaseException:  # a signal before the rename: as any other failure
                if not self.resume:
                    shutil.rmtree(self.path, ignore_errors=True)
                raise
            return False
        if not self.resume:
            shutil.rmtree(self.path, ignore_errors=True)
        if isinstance(exc, OutputError | OSError) and not isinstance(exc, UserError):
            text = str(exc).replace(str(self.path), str(self.final))
            raise OutputError(text + ("; finished points are kept for a rerun" if self.resume
                                      else "; no results folder was written")) from None
        return False

    def commit(self) -> None:
        """Give the finished folder its name; an earlier results folder there is replaced
        (with --overwrite) at this moment only."""
        stage("commit")
        final, old = self.final, None
        if final.is_dir() and any(final.iterdir()) and not (self.overwrite or self.resume):
            raise OutputError(f"output folder {cut(final)} was filled by another run "
                              f"meanwhile; this run's results are in {cut(self.path)}")
        with signals_deferred():  # the renames and the old folder's removal: all or nothing
            if signal_received() is not None:  # its handler's exception was lost: stop here
                raise KeyboardInterrupt
            if final.is_dir() and any(final.iterdir()):
                old = final.parent / f".{final.name}.old-{uuid.uuid4().hex[:8]}"
                os.rename(final, old)
            elif final.is_dir():
                final.rmdir()
            (self.path / MARKER).unlink(missing_ok=True)
            os.rename(self.path, final)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)


class StagedFiles:
    """Files that appear together or not at all, beside one another in ``folder`` (a plan and
    its simulated pair): written into a temporary folder there (``.NAME.partial-PID-XXXXXX``,
    with the marker, cleared like a results folder's) and moved into place at once when the
    block ends cleanly; an exception or a signal before that leaves none of them.

    Args:
        folder: where the files go.
        name: the first file's name (names the temporary folder).
    """

    def __init__(self, folder: Path, name: str) -> None:
        self.folder = folder
        stem = partial_stem(name)
        self.path = folder / f"{stem}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        try:
            _remove_stale(folder, stem)
            self.path.mkdir()
            (self.path / MARKER).write_text(f"{os.getpid()}\n")
        except OSError as exc:
            kind = OutputError if exc.errno in DISK_FULL else UserError
            raise kind(f"folder {cut(folder)} is not writable: {exc.strerror or exc}") from None

    def __enter__(self) -> StagedFiles:
        return self

    def __exit__(self, typ, exc, tb) -> bool:
        try:
            if typ is None:
                self.commit()
        finally:
            shutil.rmtree(self.path, ignore_errors=True)
        return False

    def commit(self) -> None:
        """Move every file into ``folder`` (replacing files of the same names)."""
        stage("commit")
        names = sorted(f.name for f in self.path.iterdir() if f.name != MARKER)
        if signal_received() is not None:
            raise KeyboardInterrupt
        try:
            with signals_deferred():  # a signal meanwhile is handled once all are in place
                for name in names:
                    os.replace(self.path / name, self.folder / name)
        except KeyboardInterrupt as exc:
            exc.args = (f"{', '.join(names)} were written completely before it came",)
            raise


def partial_stem(name: str) -> str:
    """``.NAME.partial``, the temporary folder's name for ``NAME`` (cut to 200 bytes of it, so
    that ``-PID-XXXXXX`` still fits in a file name)."""
    short_name = os.fsencode(name)[:200].decode(errors="ignore") or "_"
    return f".{short_name}{PARTIAL}"


def _ours(folder: Path) -> bool:
    """A temporary folder this project made: a real folder with the marker inside."""
    return folder.is_dir() and not folder.is_symlink() and (folder / MARKER).is_file()


def _remove_stale(parent: Path, stem: str) -> None:
    """Remove the temporary folders ``STEM-PID-XXXXXX`` of killed runs (their PID not alive)
    in ``parent``: only those this project made (:func:`_ours`), never a user's folder named
    like one, and the name matched literally (an ``--out`` of ``*`` matches itself only)."""
    name = re.compile(rf"{re.escape(stem)}-(\d+)-[0-9a-f]{{6}}")
    for stale in parent.glob(f"{glob.escape(stem)}-*"):
        m = name.fullmatch(stale.name)
        if m and _ours(stale) and not _alive(m.group(1)):
            shutil.rmtree(stale, ignore_errors=True)


def _alive(pid: str) -> bool:
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


def manifest(config: dict, **extra) -> dict:
    """A manifest: when, with what and from which commit (``armsim.io.provenance``), the
    configuration and extra fields."""
    return {**provenance(), "config": config, **extra}


def write_table(rows: list[dict], stem: Path | str, title: str = "") -> list[Path]:
    """Write rows (dicts with the same keys) as ``stem.md``, ``stem.csv`` and ``stem.json``."""
    import csv
    import io
    import math

    stem = Path(stem)
    keys = list(rows[0]) if rows else []
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    paths = [stem.with_suffix(".md"), stem.with_suffix(".csv"), stem.with_suffix(".json")]
    atomic_write_text(paths[0], "\n".join(([f"### {title}", ""] if title else [])
                                          + [markdown_table(rows)]) + "\n")
    atomic_write_text(paths[1], buf.getvalue())
    atomic_write_json(paths[2], [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                                  for k, v in r.items()} for r in rows])
    return paths


def markdown_table(rows: list[dict], keys: list[str] | None = None) -> str:
    """Rows as a markdown table (numbers as ``format_cell`` prints them)."""
    keys = keys or (list(rows[0]) if rows else [])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(format_cell(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(lines)
