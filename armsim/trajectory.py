"""The record of a run of N >= 1 arms, one row per physics step (one record type for all)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armsim.io import atomic_writer

COLUMNS = ("time_s", "reference_rad", "angle_rad", "velocity_rad_s", "voltage_v", "current_a",
           "torque_nm", "payload_kg")
ARM_COLUMNS = COLUMNS[1:]  # one value per arm and step


@dataclass(frozen=True)
class Trajectory:
    """Recorded run: ``time_s`` (n_steps,) and every other column (n_steps, n_arms).

    Row k holds the state at ``time_s[k]`` (angle, velocity, current at that instant), the
    reference at that time, and the voltage applied and the mean motor torque over
    ``[time_s[k], time_s[k] + dt)``: ``torque_nm`` is N Kt times the step's mean current, the
    motor's torque at the joint through an ideal gear, before the gearbox's loss (a friction
    on the joint, ``armsim.motor``). As python-control squeezes single-input responses, a
    column of a one-arm trajectory reads as a 1-D array (``traj.angle_rad[k]``); ``arm(k)``
    gives arm k of a batch as a one-arm trajectory.
    """

    time_s: np.ndarray
    columns: dict[str, np.ndarray]

    def __post_init__(self) -> None:
        n = self.time_s.shape[0]
        for name in ARM_COLUMNS:
            if self.columns[name].shape[0] != n or self.columns[name].ndim != 2:
                raise ValueError(f"column {name} must have shape ({n}, n_arms)")

    @property
    def n_arms(self) -> int:
        return self.columns["angle_rad"].shape[1]

    @property
    def n_steps(self) -> int:
        return self.time_s.shape[0]

    def __getattr__(self, name: str) -> np.ndarray:
        if name in ARM_COLUMNS:
            col = self.columns[name]
            return col[:, 0] if col.shape[1] == 1 else col
        raise AttributeError(name)

    def arm(self, k: int) -> Trajectory:
        """Arm k as a one-arm trajectory (views, no copies)."""
        return Trajectory(self.time_s, {c: v[:, k:k + 1] for c, v in self.columns.items()})

    @property
    def data(self) -> np.ndarray:
        """A one-arm trajectory as one (n_steps, len(COLUMNS)) array, in ``COLUMNS`` order."""
        if self.n_arms != 1:
            raise ValueError("data is one arm's table: use arm(k).data for a batch")
        return np.column_stack([self.time_s] + [self.columns[c][:, 0] for c in ARM_COLUMNS])

    def to_csv(self, path: Path | str) -> None:
        """Write a one-arm trajectory as CSV with a header of ``COLUMNS`` (atomically, streamed
        to the file in blocks of rows: a long run needs no second copy in memory)."""
        data = self.data
        with atomic_writer(path, text=True) as fh:
            fh.write(",".join(COLUMNS) + "\n")
            for start in range(0, len(data), 100_000):
                np.savetxt(fh, data[start:start + 100_000], delimiter=",", fmt="%.9g")

    @classmethod
    def from_csv(cls, path: Path | str) -> Trajectory:
        """A one-arm trajectory read back from :meth:`to_csv`'s file.

        Raises:
            UserError: the file is not such a CSV (one line naming it).
        """
        from armsim.errors import UserError, cut
        from armsim.io import input_file

        path = input_file(path, "trajectory CSV")
        shown = cut(path)
        try:
            with open(path, encoding="utf-8") as fh:
                header = fh.readline(10_000).strip().split(",")
            missing = [c for c in COLUMNS if c not in header]
            if missing:
                raise UserError(f"{shown}: not a trajectory CSV (no column {missing[0]})")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "input contained no data": refused below
                data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
        except UnicodeDecodeError:
            raise UserError(f"{shown}: not a trajectory CSV (not UTF-8 text)") from None
        except ValueError as exc:
            if isinstance(exc, UserError):
                raise
            raise UserError(f"{shown}: not a trajectory CSV ({str(exc).splitlines()[0]})"
                            ) from None
        if data.shape[0] == 0:
            raise UserError(f"{shown}: a trajectory CSV without rows (only its header)")
        if data.shape[1] != len(header):
            raise UserError(f"{shown}: not a trajectory CSV ({data.shape[1]} values a row, "
                            f"{len(header)} columns)")
        bad = ~np.isfinite(data).all(axis=0)
        if bad.any():
            raise UserError(f"{shown}: column {header[int(np.argmax(bad))]} holds a value that "
                            f"is not a finite number (NaN or inf); a trajectory holds finite "
                            f"numbers only")
        t = data[:, header.index("time_s")]
        if np.any(np.diff(t) <= 0):
            raise UserError(f"{shown}: time_s does not increase from row to row")
        cols = {c: data[:, header.index(c)][:, None] for c in ARM_COLUMNS}
        return cls(t, cols)
