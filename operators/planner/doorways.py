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

from .grid import OCCUPIED, UNKNOWN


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


def _gaps_along_rows(occ: np.ndarray, unknown: np.ndarray, min_gap: int, max_gap: int, wall: int,
                     side: int) -> np.ndarray:
    """Gap cells of walls that run along the rows (see the module docstring)."""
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
    ok &= np.maximum(wlen[rows, left], wlen[rows, right]) >= wall
    if not ok.any():
        return ok
    near_unknown = unknown.copy()
    for d in range(1, side + 1):
        near_unknown[d:] |= unknown[:-d]
        near_unknown[:-d] |= unknown[d:]
    return ok & near_unknown


def doorway_masks(grid: np.ndarray, res: float, min_gap_m: float = 0.6, max_gap_m: float = 2.2,
                  wall_m: float = 1.5, side_m: float = 0.75) -> tuple[np.ndarray, np.ndarray, int]:
    """The opening cells of walls along the rows and along the columns, and the side band in cells."""
    g = np.asarray(grid)
    occ, unk = g == OCCUPIED, g == UNKNOWN
    lo, hi = max(1, int(round(min_gap_m / res))), max(1, int(round(max_gap_m / res)))
    wall, side = max(1, int(round(wall_m / res))), max(1, int(round(side_m / res)))
    rows = _gaps_along_rows(occ, unk, lo, hi, wall, side)
    cols = _gaps_along_rows(occ.T, unk.T, lo, hi, wall, side).T
    return rows, cols, side


def doorway_mask(grid: np.ndarray, res: float, min_gap_m: float = 0.6, max_gap_m: float = 2.2,
                 wall_m: float = 1.5, side_m: float = 0.75) -> np.ndarray:
    """H×W bool: the cells of openings in mapped walls (module docstring); ``grid`` holds the
    coverage codes (unknown / free / occupied)."""
    rows, cols, _ = doorway_masks(grid, res, min_gap_m, max_gap_m, wall_m, side_m)
    return rows | cols


def openings(grid: np.ndarray, res: float,
             masks: tuple[np.ndarray, np.ndarray, int] | None = None) -> list[tuple[float, float, float, float]]:
    """Each opening of :func:`doorway_mask` as ``(row, col, d_row, d_col)`` in cells: its centre
    and the unit normal of its wall pointing to the side with more unknown cells (the way in).
    ``masks``: :func:`doorway_masks` of the grid when the caller has them already."""
    g = np.asarray(grid)
    unk = g == UNKNOWN
    rows, cols, side = masks if masks is not None else doorway_masks(g, res)
    out = []
    for mask, axis in ((rows, 0), (cols, 1)):
        lab, n = label(mask)
        for k in range(1, n + 1):
            rc = np.argwhere(lab == k)
            r, c = rc.mean(0)
            lo, hi = rc[:, axis].min(), rc[:, axis].max()
            span = slice(rc[:, 1 - axis].min(), rc[:, 1 - axis].max() + 1)
            before = unk[max(0, lo - side):lo, span] if axis == 0 else unk[span, max(0, lo - side):lo]
            after = unk[hi + 1:hi + 1 + side, span] if axis == 0 else unk[span, hi + 1:hi + 1 + side]
            sign = 1.0 if after.sum() >= before.sum() else -1.0
            out.append((float(r), float(c), sign if axis == 0 else 0.0, sign if axis == 1 else 0.0))
    return out
