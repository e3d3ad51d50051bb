"""Openings in mapped walls: gaps a door's width wide in a straight occupied line, with unknown
space beside them.

Why: a frontier's information gain counts the unknown area its camera could see within a few
metres; unknown space behind a wall counts nothing, so a building seen from the outside is worth
less than any stretch of open yard, and on the full-size indoor world the robot circled the
building in the ring of free space its depth reaches, past the one open door (session 10: four
of five report missions). A gap in a long wall is the cheapest evidence of a way in that the
coverage grid holds; the frontier cells beside one get extra gain (``ExplorationConfig.door_gain_m2``)
so that looking through it competes with the yard.

The search runs along grid rows and columns only: walls at other angles give no openings
(a limit of this detector, not of the planner). A gap is a run of non-occupied cells between
two occupied runs, one of them at least ``wall_m`` long (the other may be an open door's leaf or a
piece of wall seen only in part: session 11's recordings), ``min_gap_m``-``max_gap_m`` long; walls may be a
cell off the line (the mask is thickened by one cell across it). It counts when some cell
within ``side_cells`` across it is unknown — a gap with known space on both sides has been
looked through.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import label

from .grid import FREE, OCCUPIED, UNKNOWN


def _runs_along_rows(line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a boolean H×W mask: per cell, the length of the True run it is in (0 where False),
    and the index of the run's first column (where True)."""
    H, W = line.shape
    cols = np.broadcast_to(np.arange(W), (H, W))
    # start of the current run: last column at or before c where the run began
    begin = line & ~np.pad(line, ((0, 0), (1, 0)))[:, :-1]
    start = np.maximum.accumulate(np.where(begin, cols, -1), axis=1)
    end_flag = line & ~np.pad(line, ((0, 0), (0, 1)))[:, 1:]
    end = np.minimum.accumulate(np.where(end_flag, cols, W)[:, ::-1], axis=1)[:, ::-1]
    length = np.where(line, end - start + 1, 0)
    return length, start


def _wall_gaps_along_rows(occ: np.ndarray, min_gap: int, max_gap: int, wall: int, both: int = 1) -> np.ndarray:
    """Gap cells of walls that run along the rows, whatever lies beside them (module docstring);
    the shorter of the two occupied runs at least ``both`` cells long."""
    H, W = occ.shape
    thick = occ.copy()
    thick[1:] |= occ[:-1]
    thick[:-1] |= occ[1:]
    gap = ~thick
    glen, gstart = _runs_along_rows(gap)
    wlen, _ = _runs_along_rows(thick)
    rows = np.arange(H)[:, None]
    left = np.clip(gstart - 1, 0, W - 1)
    right = np.clip(gstart + glen, 0, W - 1)
    bounded = (gstart >= 1) & (gstart + glen <= W - 1)
    ok = gap & bounded & (glen >= min_gap) & (glen <= max_gap)
    # a wall on one side at least: the other may be a door leaf or a piece of wall seen in part
    wl, wr = wlen[rows, left], wlen[rows, right]
    return ok & (np.maximum(wl, wr) >= wall) & (np.minimum(wl, wr) >= both)


def _beside(mask: np.ndarray, side: int, above: bool = True, below: bool = True) -> np.ndarray:
    """Cells with a ``mask`` cell within ``side`` rows above (higher row index) and/or below."""
    out = np.zeros_like(mask)
    for d in range(1, side + 1):
        if below:
            out[d:] |= mask[:-d]
        if above:
            out[:-d] |= mask[d:]
    return out


def _gaps_along_rows(occ: np.ndarray, unknown: np.ndarray, min_gap: int, max_gap: int, wall: int,
                     side: int) -> np.ndarray:
    """Openings along the rows: wall gaps with unknown space beside them."""
    ok = _wall_gaps_along_rows(occ, min_gap, max_gap, wall)
    return ok & _beside(unknown, side) if ok.any() else ok


def _looked_through_along_rows(occ: np.ndarray, free: np.ndarray, min_gap: int, max_gap: int, wall: int,
                               side: int) -> np.ndarray:
    """Passages along the rows: wall gaps seen free, with free space on both sides, a wall on both
    ends (where two walls meet, a ragged corner leaves free cells between one wall and the other's
    end).  Limits: a bush in the yard with its shadow once made one (indoor-1 tuning seed 3,
    session 16), and with a wall of 1.5 m required on both ends the building's exit was found in
    none of three runs before the robot went through."""
    ok = _wall_gaps_along_rows(occ, min_gap, max_gap, wall, both=min_gap) & free
    return ok & _beside(free, side, below=False) & _beside(free, side, above=False) if ok.any() else ok


def _in_cells(res: float, *metres: float) -> tuple[int, ...]:
    return tuple(max(1, int(round(m / res))) for m in metres)


def _along_both(find, occ: np.ndarray, other: np.ndarray, cells: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``find`` along the rows, and along the columns (on the transposed grids)."""
    return find(occ, other, *cells), find(occ.T, other.T, *cells).T


def doorway_mask(grid: np.ndarray, res: float, min_gap_m: float = 0.6, max_gap_m: float = 2.2,
                 wall_m: float = 1.5, side_m: float = 0.75) -> np.ndarray:
    """H×W bool: the cells of openings in mapped walls (module docstring); ``grid`` holds the
    coverage codes (unknown / free / occupied)."""
    g = np.asarray(grid)
    rows, cols = _along_both(_gaps_along_rows, g == OCCUPIED, g == UNKNOWN,
                             _in_cells(res, min_gap_m, max_gap_m, wall_m, side_m))
    return rows | cols


def passages(grid: np.ndarray, res: float, robot_rc: tuple[float, float], min_gap_m: float = 0.75,
             max_gap_m: float = 2.2, wall_m: float = 1.5, side_m: float = 0.75) -> list[tuple[float, float, float, float]]:
    """Gaps a door's width wide in mapped walls that the camera has looked through (the gap's cells
    seen free and free space on both sides), as ``(row, col, d_row, d_col)``: the centre and the
    unit normal pointing away from ``robot_rc`` (row, col), the side the robot has not been on.

    Why: an opening stops being one (:func:`doorway_mask`) once both its sides are known, and a
    robot that has looked through the building's only door from the yard then weighed the corridor
    beyond it (a 2 m strip walled on both sides, little unknown in view) against the open yard, whose
    frontiers a tree's shadow on the outside wall or a fence seen in part made openings too, and drove
    on round the building (indoor-1, session 15: six of fifteen failures stood within 3 m of the door).
    Occlusions and walls seen in part leave unknown gaps, never free ones: a free gap is a way through."""
    g = np.asarray(grid)
    cells = _in_cells(res, min_gap_m, max_gap_m, wall_m, side_m)
    rows, cols = _along_both(_looked_through_along_rows, g == OCCUPIED, g == FREE, cells)
    lo = cells[0]
    out = []
    for mask, axis in ((rows, 0), (cols, 1)):
        lab, n = label(mask)
        for k in range(1, n + 1):
            rc = np.argwhere(lab == k)
            if rc[:, 1 - axis].max() - rc[:, 1 - axis].min() + 1 < lo:
                continue                 # a free cell or two in a wall seen in part: not a way through
            r, c = rc.mean(0)
            sign = 1.0 if (robot_rc[axis] < (r, c)[axis]) else -1.0
            out.append((float(r), float(c), sign if axis == 0 else 0.0, sign if axis == 1 else 0.0))
    return out
