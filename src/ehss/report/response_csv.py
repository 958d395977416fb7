"""The time responses of several runs as one CSV (the data of :func:`plot_response`)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..io import atomic_path
from .figures import _check_labels

__all__ = ["write_response_csv"]


def write_response_csv(results, labels, path) -> Path:
    """Write the runs side by side: ``t_s, r_m`` then ``<label>_xi1_m, <label>_e1_m,
    <label>_u_A`` for each run. All runs share the time grid of the longest one; a failed
    run's series ends at its failure and its cells after it are empty."""
    results, labels = _check_labels(results, labels)
    ref = max(results, key=lambda res: res.t.size)
    t = np.asarray(ref.t)
    for k, res in enumerate(results):
        if not np.array_equal(res.t, t[: res.t.size]) or (res.t.size < t.size and res.success):
            raise ValueError(
                f"results must share one time grid: results[{k}] ({labels[k]!r}) has "
                f"{res.t.size} samples on [{res.t[0]:g}, {res.t[-1]:g}] s, the longest run has "
                f"{t.size} on [{t[0]:g}, {t[-1]:g}] s (only a failed run may end early)"
            )
    if len(set(labels)) != len(labels):
        raise ValueError(f"labels must be unique to name CSV columns, got {labels}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ["t_s", "r_m"]
    cols = [t, ref.r]

    def padded(v):
        return np.concatenate([v, np.full(t.size - v.size, np.nan)])

    for res, label in zip(results, labels, strict=True):
        header += [f"{label}_xi1_m", f"{label}_e1_m", f"{label}_u_A"]
        cols += [padded(res.x[:, 0]), padded(res.e1), padded(res.u)]
    # One format string per row rather than csv.writer over f-string cells (the figure CSVs
    # hold tens of thousands of rows), with the same bytes: csv's "\r\n", "%.12g" is
    # f"{v:.12g}", and a missing number (NaN) an empty cell.
    line = ",".join(["%.12g"] * len(cols)) + "\r\n"
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        csv.writer(fh).writerow(header)
        fh.writelines(
            (line % tuple(row)).replace("nan", "") for row in np.column_stack(cols).tolist()
        )
    return path
