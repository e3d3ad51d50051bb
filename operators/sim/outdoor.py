"""The outdoor world: a riverside park between two roads, with buildings and a parking lot.

Bands from south to north (full size 180 × 120 m = 21,600 m²; ``scale`` shortens x only):

    y   0 –  21  buildings (entrances on their north faces)
       21 –  26  wide pavement          26 – 33  main road           33 – 36  pavement
       36 –  78  parking lot (west), park with paths, trees, bushes, benches (rest),
                 a cross road joining the two roads
       78 –  81  pavement               81 – 88  river road (road blockage)   88 – 91 pavement
       91 –  99  riverside grass, a boardwalk on the bank, a path to the pier
       99 – 116  river, with a pier (entrance gate on the bank)
      116 – 120  far bank (out of reach)

Cars stand in the lot (one of them a white minivan) and along the main road.
"""
from __future__ import annotations

import math

import numpy as np

from . import furniture as fu
from .builder import Builder
from .furniture import Placement

HEIGHT = 120.0
BANK_Y = 99.0
FAR_BANK_Y = 116.0
Z_GRASS, Z_ROAD, Z_LOT, Z_PAVE, Z_DECK, Z_WATER = 0.0, 0.012, 0.014, 0.03, 0.12, -0.35


def build(b: Builder, rng: np.random.Generator, scale: float) -> dict:
    width = max(60.0, 180.0 * scale)
    W = width

    grass_m = b.material("grass", repeat=(0.4, 0.4))
    pave_m = b.material("paving", repeat=(0.5, 0.5))
    # roads: the texture holds one road width across, so it is repeated along the length only
    road_w = 7.0

    def road_mat(length: float, along_x: bool) -> str:
        n = max(1.0, round(length / road_w))
        return b.material("road", repeat=(n, 1.0) if along_x else (1.0, n), uniform=False)

    # ---- ground: grass everywhere on land, water between the banks
    g = b.instance("grass", "park")
    b.slab(g, 0.0, 0.0, W, BANK_Y, Z_GRASS, 0.6, grass_m)
    g2 = b.instance("grass", "far bank")
    b.slab(g2, 0.0, FAR_BANK_Y, W, HEIGHT, Z_GRASS, 0.6, grass_m)
    river = b.instance("river", "river")
    b.slab(river, 0.0, BANK_Y, W, FAR_BANK_Y, Z_WATER, 0.2, b.material("water", repeat=(0.15, 0.15),
                                                                        specular=0.6, shininess=0.8), kind="water")
    b.region("river", 0.0, BANK_Y, W, FAR_BANK_Y)

    def pavement(x0, y0, x1, y1, label=""):
        inst = b.instance("pavement", label)
        b.slab(inst, x0, y0, x1, y1, Z_PAVE, 0.05, pave_m)
        return inst

    def road_x(y0, y1, x0, x1, label):
        inst = b.instance("road", label)
        b.slab(inst, x0, y0, x1, y1, Z_ROAD, 0.05, road_mat(x1 - x0, True))
        return inst

    pavement(0.0, 21.0, W, 26.0, "main road south")
    road_x(26.0, 33.0, 0.0, W, "main road")
    pavement(0.0, 33.0, W, 36.0, "main road north")
    pavement(0.0, 78.0, W, 81.0, "river road south")
    road_x(81.0, 88.0, 0.0, W, "river road")
    pavement(0.0, 88.0, W, 91.0, "river road north")

    # cross road between the two roads (a y-running box turned 90° carries the texture along y)
    xr = float(rng.uniform(0.52, 0.6) * W)
    cross = b.instance("road", "cross road")
    b.box(cross, (xr + road_w / 2, (36.0 + 78.0) / 2, Z_ROAD - 0.025), ((78.0 - 36.0) / 2, road_w / 2, 0.025),
          road_mat(78.0 - 36.0, True), yaw=math.pi / 2, kind="ground")
    pavement(xr - 3.0, 36.0, xr, 78.0, "cross road west")
    pavement(xr + road_w, 36.0, xr + road_w + 3.0, 78.0, "cross road east")

    # ---- parking lot on the west of the middle zone, with a driveway to the main road
    lx0 = float(rng.uniform(0.04, 0.08) * W)
    lot_w = min(36.0, 0.3 * W)
    lx1, ly0, ly1 = lx0 + lot_w, 40.0, 70.0
    lot = b.instance("parking lot", "parking lot")
    n_stalls = int(lot_w // 2.8)
    stall = lot_w / n_stalls
    # two 15 m slabs, each holding two rows of stalls where its texture paints them
    lot_m = b.material("parking", repeat=(n_stalls / 4, 1.0), uniform=False)
    b.slab(lot, lx0, ly0, lx1, ly0 + 15.0, Z_LOT, 0.05, lot_m)
    b.slab(lot, lx0, ly0 + 15.0, lx1, ly1, Z_LOT, 0.05, lot_m)
    b.region("parking lot", lx0, ly0, lx1, ly1)
    dx = (lx0 + lx1) / 2
    drive = b.instance("road", "driveway")
    b.slab(drive, dx - 3.0, 33.0, dx + 3.0, ly0, Z_ROAD + 0.02, 0.05, road_mat(7.0, True))
    cars = []
    van_slot = int(rng.integers(n_stalls))
    van_row = int(rng.integers(4))
    rows = ((ly0 + 2.5, math.pi / 2), (ly0 + 12.5, -math.pi / 2), (ly0 + 17.5, math.pi / 2), (ly1 - 2.5, -math.pi / 2))
    for row, (cy, yaw) in enumerate(rows):
        for k in range(n_stalls):
            is_van = row == van_row and k == van_slot
            if is_van or rng.random() < 0.7:
                cx = lx0 + stall * (k + 0.5)
                cars.append(fu.car(b, Placement(cx, cy, yaw), rng, minivan=is_van, label="parking lot"))
    # cars parked along the kerbs, in 6 m slots, clear of junctions and driveways
    for cy, yaw, keep in ((27.2, 0.0, (dx, xr + road_w / 2)), (31.8, math.pi, (dx, xr + road_w / 2)),
                          (81.9, 0.0, (xr + road_w / 2,)), (87.1, math.pi, (xr + road_w / 2,))):
        for cx in np.arange(6.0, W - 6.0, 6.0):
            if all(abs(cx - k) > 8.0 for k in keep) and rng.random() < 0.35:
                cars.append(fu.car(b, Placement(float(cx), cy, yaw), rng, label="street"))

    # ---- buildings on the south band, entrances facing the pavement
    entrances = []
    x = float(rng.uniform(2.0, 6.0))
    n_b = 0
    while x < W - 12.0:
        bw = float(rng.uniform(14.0, 24.0))
        bw = min(bw, W - 2.0 - x)
        bd = float(rng.uniform(12.0, 16.0))
        bh = float(rng.uniform(6.0, 14.0))
        entrances.append(_building(b, rng, x, 21.0 - bd, x + bw, 21.0, bh, n_b))
        n_b += 1
        x += bw + float(rng.uniform(6.0, 10.0))

    # ---- river side: boardwalk, pier, path
    bw0, bw1 = 0.12 * W, 0.62 * W
    board = b.instance("boardwalk", "boardwalk")
    deck_m = b.material("slats", (0.85, 0.7, 0.5, 1), repeat=(0.5, 0.5))
    b.slab(board, bw0, BANK_Y - 2.0, bw1, BANK_Y + 1.5, Z_DECK, 0.1, deck_m, kind="deck")
    rail_m = b.material("wood", (0.6, 0.45, 0.3, 1))
    b.box(board, ((bw0 + bw1) / 2, BANK_Y + 1.45, 0.95), ((bw1 - bw0) / 2, 0.04, 0.04), rail_m)
    for px in np.arange(bw0 + 0.1, bw1, 4.0):
        b.box(board, (float(px), BANK_Y + 1.45, 0.5), (0.05, 0.05, 0.5), rail_m)
    for ex in (bw0, bw1):   # end rails over the water, so the deck's open sides face land only
        b.box(board, (ex, BANK_Y + 0.75, 0.55), (0.05, 0.75, 0.45), rail_m)
    b.region("boardwalk", bw0, BANK_Y - 2.0, bw1, BANK_Y + 1.5)
    for bx in np.arange(bw0 + 6.0, bw1 - 3.0, 14.0):
        fu.bench(b, Placement(float(bx), BANK_Y - 3.2, 0.0), rng, "boardwalk")

    px = float(rng.uniform(0.74, 0.86) * W)
    pw, p_end = 3.0, FAR_BANK_Y - 4.0
    pier = b.instance("pier", "pier")
    b.slab(pier, px - pw / 2, BANK_Y - 1.0, px + pw / 2, p_end, Z_DECK, 0.12, deck_m, kind="deck")
    for side in (-1, 1):
        rx = px + side * (pw / 2 - 0.04)
        b.box(pier, (rx, (BANK_Y + p_end) / 2, 0.95), (0.04, (p_end - BANK_Y) / 2, 0.04), rail_m)
        for py in np.arange(BANK_Y + 0.2, p_end, 3.0):
            b.box(pier, (rx, float(py), 0.5), (0.05, 0.05, 0.5), rail_m)
            b.add("cylinder", pier, (px + side * (pw / 2 - 0.2), float(py), Z_WATER - 0.1), (0.15, 0.45), rail_m)
    b.box(pier, (px, p_end - 0.04, 0.55), (pw / 2, 0.04, 0.45), rail_m)
    b.region("pier", px - pw / 2, BANK_Y, px + pw / 2, p_end)
    gate = b.instance("pier entrance", "pier")
    sign = b.material("paint", (0.2, 0.35, 0.6, 1))
    gy = BANK_Y - 1.0
    for side in (-1, 1):
        b.add("cylinder", gate, (px + side * (pw / 2 + 0.15), gy, 1.35), (0.12, 1.35), rail_m)
    b.box(gate, (px, gy, 2.6), (pw / 2 + 0.3, 0.1, 0.12), rail_m)
    b.box(gate, (px, gy, 3.05), (1.2, 0.05, 0.32), sign)
    b.region("pier entrance", px - pw / 2 - 0.5, gy - 2.0, px + pw / 2 + 0.5, gy + 1.0)
    pavement(px - 1.5, 91.0, px + 1.5, gy, "pier path")

    # ---- road blockage on the river road: a line of cones and barriers closing one lane
    bx = float(rng.uniform(0.25, 0.4) * W)
    for k in range(6):
        fu.traffic_cone(b, bx - 7.5 + 1.5 * k, 84.6 + 0.3 * k, "road blockage")
    for yy in (85.4, 87.1):
        fu.barrier(b, Placement(bx + 0.5, yy, math.pi / 2), rng, 1.6, "road blockage")
    for k in range(3):
        fu.traffic_cone(b, bx + 2.0 + 1.5 * k, 86.2, "road blockage")
    b.region("road blockage", bx - 8.0, 84.5, bx + 6.0, 88.0)

    # ---- park: paths, trees, bushes, benches, lamp posts
    py0 = float(rng.uniform(50.0, 62.0))
    pavement(lx1 + 2.0, py0 - 1.25, W, py0 + 1.25, "park path")
    # a second, smaller lot off the cross road (east side), if the world is wide enough
    l2x0, l2x1, l2y0, l2y1 = xr + road_w + 3.0, xr + road_w + 3.0 + 4 * stall, 63.0, 78.0
    lot2 = None
    if l2x1 < W - 3.0:
        lot2 = b.instance("parking lot", "small parking lot")
        b.slab(lot2, l2x0, l2y0, l2x1, l2y1, Z_LOT, 0.05,
               b.material("parking", repeat=(1.0, 1.0), uniform=False))
        b.region("parking lot", l2x0, l2y0, l2x1, l2y1)
        d2 = b.instance("road", "driveway")
        b.slab(d2, xr + road_w, 68.0, l2x0, 73.0, Z_ROAD + 0.02, 0.05, road_mat(7.0, True))
        for cy, yaw in ((l2y0 + 2.5, math.pi / 2), (l2y1 - 2.5, -math.pi / 2)):
            for k in range(4):
                if rng.random() < 0.6:
                    cars.append(fu.car(b, Placement(l2x0 + stall * (k + 0.5), cy, yaw), rng, label="small parking lot"))
    east0 = (l2x1 if lot2 is not None else xr + road_w) + 6.0
    if xr - 10.0 > lx1 + 8.0:
        ppx = float(rng.uniform(lx1 + 8.0, xr - 10.0))
    else:
        ppx = float(rng.uniform(east0, max(east0 + 1.0, W - 8.0)))
    pavement(ppx - 1.25, 36.0, ppx + 1.25, 78.0, "park path")
    keep_out = [(lx0 - 3.0, 36.0, lx1 + 3.0, ly1 + 3.0), (xr - 4.0, 36.0, xr + road_w + 4.0, 78.0),
                (lx1 + 1.0, py0 - 2.5, W, py0 + 2.5), (ppx - 2.5, 36.0, ppx + 2.5, 78.0), (dx - 4, 33, dx + 4, 41),
                (xr + road_w, 61.0, l2x1 + 3.0, 78.0)]
    trees = _scatter(rng, (2.0, 38.5, W - 2.0, 76.5), 5.0, keep_out, int(W * 0.9))
    for i, (tx, ty) in enumerate(trees):
        if i % 4 == 3:
            fu.bush(b, tx, ty, rng, "park")
        else:
            fu.tree(b, tx, ty, rng, "park")
    river_keep = [(px - 3.0, 90.0, px + 3.0, BANK_Y), (bw0 - 1.0, BANK_Y - 4.5, bw1 + 1.0, BANK_Y)]
    for tx, ty in _scatter(rng, (2.0, 92.5, W - 2.0, BANK_Y - 1.5), 9.0, river_keep, int(W / 9)):
        fu.tree(b, tx, ty, rng, "riverside")
    for tx, ty in _scatter(rng, (2.0, FAR_BANK_Y + 1.0, W - 2.0, HEIGHT - 1.0), 10.0, [], int(W / 10)):
        fu.tree(b, tx, ty, rng, "far bank")
    for bx2 in np.arange(lx1 + 10.0, W - 6.0, 22.0):
        fu.bench(b, Placement(float(bx2), py0 + 2.1, math.pi), rng, "park path")
    for by in np.arange(42.0, 76.0, 16.0):
        fu.bench(b, Placement(ppx + 2.1, float(by), math.pi / 2), rng, "park path")
    for lxp in np.arange(8.0, W - 4.0, 15.0):
        fu.lamp_post(b, float(lxp), 34.8, "main road")
        fu.lamp_post(b, float(lxp) + 7.0, 89.8, "river road")
    # a hedge of bushes along the main road, with gaps for the paths and driveways
    for hx in np.arange(2.0, W - 2.0, 2.5):
        if all(abs(hx - g) > 5.0 for g in (dx, ppx, xr - 1.5, xr + road_w + 1.5)) and not (lx0 - 3 < hx < lx1 + 3):
            fu.bush(b, float(hx), 37.0, rng, "hedge")
    # picnic tables: a table between two benches
    for tx, ty in _scatter(rng, (lx1 + 6.0, 40.0, W - 6.0, 75.0), 20.0, keep_out + [(t[0] - 3, t[1] - 3, t[0] + 3, t[1] + 3) for t in trees], max(2, int(W / 30))):
        f = Placement(tx, ty, float(rng.uniform(0, math.pi)))
        fu.table(b, f, rng, 1.8, 0.8, 0.75, "picnic")
        fu.bench(b, Placement(*f.at(0, -0.75), f.yaw), rng, "picnic")
        fu.bench(b, Placement(*f.at(0, 0.75), f.yaw + math.pi), rng, "picnic")
    b.region("park", lx1 + 3.0, 36.0, W, 78.0)

    # ---- boundary fence
    fence = b.instance("fence", "boundary")
    fm = b.material("slats", (0.6, 0.55, 0.5, 1), repeat=(0.8, 0.8))
    for (cx, cy, hx, hy) in ((W / 2, 0.3, W / 2, 0.03), (W / 2, HEIGHT - 0.3, W / 2, 0.03),
                             (0.3, HEIGHT / 2, 0.03, HEIGHT / 2), (W - 0.3, HEIGHT / 2, 0.03, HEIGHT / 2)):
        b.box(fence, (cx, cy, 0.6), (hx, hy, 0.6), fm)

    # start on the pavement in front of a building's entrance, facing north
    ex, ey = entrances[int(rng.integers(len(entrances)))]
    start = (ex, ey + 2.5, math.pi / 2)
    return {
        "bounds": (0.0, 0.0, W, HEIGHT),
        "area_m2": W * HEIGHT,
        "start": start,
        "sky": True,
        "ambient": 0.45,
        "zfar": 120.0,
        "info": {"buildings": n_b, "cars": len(cars), "pier_x": px, "blockage_x": bx, "cross_road_x": xr},
    }


def _building(b: Builder, rng, x0, y0, x1, y1, h, n) -> tuple[float, float]:
    """A block with a facade texture and an entrance (glass doors under a canopy) on its north face."""
    inst = b.instance("building", f"building {n}")
    tint = [(1, 1, 1, 1), (0.9, 0.8, 0.7, 1), (0.8, 0.85, 0.9, 1), (0.95, 0.9, 0.8, 1)][int(rng.integers(4))]
    b.slab(inst, x0, y0, x1, y1, h, h, b.material("facade", tint, repeat=(1 / 6.0, 1 / 6.0)), kind="solid")
    b.slab(inst, x0 - 0.2, y0 - 0.2, x1 + 0.2, y1 + 0.2, h + 0.3, 0.3, b.material("granite", (0.5, 0.5, 0.5, 1)),
           kind="solid")
    ent = b.instance("entrance", f"building {n}")
    ex = float(rng.uniform(x0 + 3.0, x1 - 3.0))
    b.box(ent, (ex, y1 + 0.03, 1.25), (1.1, 0.03, 1.25), b.material("glass_door", uniform=False))
    b.box(ent, (ex, y1 + 0.7, 2.85), (1.6, 0.7, 0.08), b.material("metal", (0.5, 0.5, 0.55, 1)))
    for side in (-1, 1):
        b.box(ent, (ex + side * 1.2, y1 + 0.06, 1.3), (0.1, 0.06, 1.3), b.material("granite", (0.7, 0.7, 0.7, 1)))
    return ex, y1


def _scatter(rng, rect, min_d, keep_out, n) -> list[tuple[float, float]]:
    """Up to ``n`` points in ``rect``, at least ``min_d`` apart, outside the keep-out rects (dart throwing)."""
    x0, y0, x1, y1 = rect
    pts: list[tuple[float, float]] = []
    for _ in range(n * 12):
        if len(pts) >= n:
            break
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        if any(a <= x <= c and b_ <= y <= d for a, b_, c, d in keep_out):
            continue
        if all((x - px) ** 2 + (y - py) ** 2 >= min_d ** 2 for px, py in pts):
            pts.append((x, y))
    return pts
