"""Memory and disk estimates, checked before a run starts: a run too large for this machine is
refused with one line that says how much it needs and has, instead of ending in a
MemoryError, the kernel's out-of-memory killer or a full disk half-way through.

The limits: a run may plan to use up to ``MEMORY_FRACTION`` of the memory available now
(``MemAvailable`` in /proc/meminfo, and what an address-space limit, ``ulimit -v``, still
allows), and its files must fit in the free space of the output folder's file system.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
from pathlib import Path

from armsim.errors import OutputError, UserError, cut

MEMORY_FRACTION = 0.5


class ResourceError(UserError):
    """A run that needs more memory than this machine has available (exit status 2: shorten
    the run or use fewer arms)."""


def size(nbytes: float) -> str:
    """``nbytes`` in kB, MB or GB, three digits."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6)):
        if nbytes >= scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes / 1e3:.3g} kB"


def available_memory_bytes() -> int | None:
    """Memory this process may still take: MemAvailable, capped by RLIMIT_AS; None when
    unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, AttributeError):
            avail = None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        try:
            with open("/proc/self/statm") as fh:
                used = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):
            used = 0
        room = max(0, soft - used)
        avail = room if avail is None else min(avail, room)
    return avail


def check_memory(nbytes: float, what: str, hint: str = "shorten the run") -> None:
    """Refuse (ResourceError) a plan of ``nbytes`` above ``MEMORY_FRACTION`` of the memory
    available; ``what`` says what needs it."""
    avail = available_memory_bytes()
    if avail is not None and nbytes > MEMORY_FRACTION * avail:
        raise ResourceError(f"{what} needs about {size(nbytes)} of memory, more than "
                            f"{MEMORY_FRACTION:.0%} of the {size(avail)} available; "
                            f"{hint}")


def check_disk(folder: Path | str, nbytes: float, what: str) -> None:
    """Refuse (OutputError, exit status 1) writing about ``nbytes`` into ``folder`` when its
    file system has less free space."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if nbytes > free:
        raise OutputError(f"{what} need about {size(nbytes)} in {cut(folder)}, but only "
                          f"{size(free)} is free; nothing was written")


def die_with_parent(parent_pid: int) -> None:
    """Ask Linux to send this process SIGTERM when its parent dies (PR_SET_PDEATHSIG), even
    when the parent is killed with SIGKILL: a worker process never outlives the run that
    started it. Elsewhere the parent's own cleanup remains."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(128 + signal.SIGTERM)


ARM_STEPS_LOG = "ARMSIM_ARM_STEPS_LOG"  # where every Plant.run appends what it simulated


def note_arm_steps(arm_steps: int, physics_dt_s: float) -> None:
    """Append ``ARM_STEPS SIMULATED_ARM_SECONDS`` to the file the environment variable
    ``ARMSIM_ARM_STEPS_LOG`` names (nothing where it is unset): each closed-loop run of a
    plant says what it simulated, from any process (pool and Ray workers inherit the
    variable), one short line per run written in one append (the reproduction's per-step
    time table sums them)."""
    path = os.environ.get(ARM_STEPS_LOG)
    if not path:
        return
    line = f"{int(arm_steps)} {arm_steps * physics_dt_s!r}\n".encode()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
        finally:
            os.close(fd)
    except OSError:
        pass  # a count is a report, never a reason for a run to fail


def read_arm_steps(path: Path | str) -> tuple[int, float]:
    """(arm-steps, arm-seconds) summed over a ``note_arm_steps`` file (0, 0.0 if none)."""
    steps, seconds = 0, 0.0
    try:
        text = Path(path).read_text()
    except OSError:
        return 0, 0.0
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 2:
            steps, seconds = steps + int(parts[0]), seconds + float(parts[1])
    return steps, seconds
