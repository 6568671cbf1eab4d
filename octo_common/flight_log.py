"""The flight log: one row per control step, the same columns wherever a flight is flown.

Required columns (``octo-sim offline --log``, ``octo-sitl --log``)::

    t,x,y,z,phi,theta,psi,vx,vy,vz,p,q,r,omega1..omega8,w_est1..w_est8

followed by the demands and controls that make the log self-explaining::

    x_ref,y_ref,z_ref,phi_c,theta_c,psi_c,nu1..nu4,omega_cmd1..omega_cmd8,w_true1..w_true8,
    saturated,authority,mode,spin_rate

Units: s, m (NED), rad, m/s, rad/s.  ``omega`` are the rotor speeds the plant
spins (in process) or the measured ones (through the simulator link), ``w_est``
the effectiveness the allocator used, ``w_true`` the plant's, ``saturated`` 1
when the allocation of a usable rotor was clipped, ``authority`` the allocation
level (0 full, 1 no yaw, 2 thrust only, 3 none), ``mode`` the core's (0 the paper's
full-authority design, 1 yaw given up: spinning) and ``spin_rate`` the body yaw rate
it flew on (rad/s).

Owns: the log's columns, its CSV form, the authority and mode codes.
Must not: compute metrics (metrics.py does).
"""

from __future__ import annotations

import csv
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

N_ROTORS = 8

#: The allocation's authority levels, best first, and their code in the ``authority``
#: column (0 full .. 3 none; :mod:`autopilot.control.allocation` flies them).
AUTHORITY_NAMES: tuple[str, ...] = ("full", "no_yaw", "thrust_only", "none")
AUTHORITY_CODES: dict[str, int] = {name: i for i, name in enumerate(AUTHORITY_NAMES)}
#: The flight-control core's modes and their code in the ``mode`` column.
MODE_NAMES: tuple[str, ...] = ("full", "yaw_free")
MODE_CODES: dict[str, int] = {name: i for i, name in enumerate(MODE_NAMES)}


def _rotor_columns(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}{i}" for i in range(1, N_ROTORS + 1))


REQUIRED_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r",
    *_rotor_columns("omega"), *_rotor_columns("w_est"),
)
EXTRA_COLUMNS: tuple[str, ...] = (
    "x_ref", "y_ref", "z_ref", "phi_c", "theta_c", "psi_c", "nu1", "nu2", "nu3", "nu4",
    *_rotor_columns("omega_cmd"), *_rotor_columns("w_true"), "saturated", "authority",
    "mode", "spin_rate",
)
COLUMNS: tuple[str, ...] = REQUIRED_COLUMNS + EXTRA_COLUMNS


class FlightLog:
    """Rows appended into a preallocated array (grown when full)."""

    def __init__(self, expected_rows: int = 1024, columns: tuple[str, ...] = COLUMNS):
        self.columns = columns
        self._data = np.empty((max(int(expected_rows), 1), len(columns)))
        self.n = 0

    def append(self, row) -> None:
        if self.n == self._data.shape[0]:
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self.n] = row
        self.n += 1

    def array(self) -> np.ndarray:
        return self._data[: self.n]

    def as_dict(self) -> dict[str, np.ndarray]:
        data = self.array()
        return {name: data[:, i] for i, name in enumerate(self.columns)}

    def write_csv(self, path: str | Path) -> None:
        write_csv(path, self.columns, self.array())


def write_csv(path: str | Path, columns, rows: np.ndarray) -> None:
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(columns) + "\n")
        np.savetxt(fh, rows, delimiter=",", fmt="%.10g")


def read_csv_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a log written by :func:`write_csv` (or any CSV with a header of column names).

    A blank cell reads as NaN.  Raises ValueError naming the file on a missing, empty or
    garbled file.
    """
    path = Path(path)
    with _opened(path) as fh:
        first = fh.readline()
        header = [name.strip() for name in next(csv.reader([first]), [])]
        values = _read_numbers(fh, len(header)) if header else None
    if values is None:               # not a plain table of numbers: read it cell by cell
        return _read_csv_log_by_cell(path)
    _check_header(path, header)
    return {name: values[:, j] for j, name in enumerate(header)}


@contextmanager
def _opened(path: Path):
    """The log open for reading; a file that cannot be read, or is not text, as the
    ValueError naming it."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            yield fh
    except OSError as exc:
        raise ValueError(f"{path}: cannot read log: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV log") from None


def _read_numbers(fh, n_columns: int) -> np.ndarray | None:
    """The rest of ``fh`` as rows of ``n_columns`` numbers, read by numpy's CSV parser
    (the same values as ``float`` of each cell); None when it is anything else (a blank
    cell, a short row, text), for the careful reader to judge."""
    try:
        with warnings.catch_warnings():          # a header alone: "input contained no data"
            warnings.simplefilter("ignore", UserWarning)
            values = np.loadtxt(fh, delimiter=",", ndmin=2, comments=None, dtype=float)
    except ValueError:
        return None
    if values.size == 0:
        return np.empty((0, n_columns))
    return values if values.shape[1] == n_columns else None


def _check_header(path: Path, header: list[str]) -> None:
    if any(not name for name in header):
        raise ValueError(f"{path}: blank column name in the header")
    if len(set(header)) != len(header):
        raise ValueError(f"{path}: repeated column name in the header")


def _read_csv_log_by_cell(path: Path) -> dict[str, np.ndarray]:
    """:func:`read_csv_log` one cell at a time: blank cells as NaN, and the line and
    column of the first cell that is not a number."""
    with _opened(path) as fh:
        rows = [row for row in csv.reader(fh) if row]
    if not rows:
        raise ValueError(f"{path}: empty log")
    header = [name.strip() for name in rows[0]]
    _check_header(path, header)
    values = np.empty((len(rows) - 1, len(header)))
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{path}: line {line}: {len(row)} fields, header has {len(header)}")
        for j, cell in enumerate(row):
            cell = cell.strip()
            try:
                values[line - 2, j] = float(cell) if cell else np.nan
            except ValueError:
                raise ValueError(f"{path}: line {line}, column {header[j]}: "
                                 f"not a number: {cell!r}") from None
    return {name: values[:, j] for j, name in enumerate(header)}


def wrap_pi(angle):
    """Angles (scalar or array) wrapped into [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def deviation_series(run, twin) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``run``: distance from the twin's position (m) and the largest Euler-angle
    difference (deg).  The twin is interpolated onto the run's times (exact when they share
    them); rows outside the twin's time span are NaN."""
    t = run["t"]
    inside = (t >= twin["t"][0] - 1e-12) & (t <= twin["t"][-1] + 1e-12)

    def on_run_time(column: str, unwrap: bool = False) -> np.ndarray:
        values = np.unwrap(twin[column]) if unwrap else twin[column]
        return np.interp(t, twin["t"], values)

    position = np.sqrt(sum((run[c] - on_run_time(c)) ** 2 for c in ("x", "y", "z")))
    attitude = np.degrees(np.max(np.abs([wrap_pi(run[c] - on_run_time(c, unwrap=True))
                                         for c in ("phi", "theta", "psi")]), axis=0))
    position[~inside] = np.nan
    attitude[~inside] = np.nan
    return position, attitude


#: The estimate the controller flew on, beside the truth (in-process flights that ran an
#: estimator): ``x_est .. r_est``, the state columns with ``_est`` appended.
STATE_COLUMNS: tuple[str, ...] = REQUIRED_COLUMNS[1:13]
ESTIMATE_COLUMNS: tuple[str, ...] = tuple(f"{c}_est" for c in STATE_COLUMNS)
