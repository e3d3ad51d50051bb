"""The training-pose sampler: indoor views inside the building, more of them at small things."""
from __future__ import annotations

import numpy as np

from operators.encoder.learned.dataset import PoseSampler, world_for
from operators.encoder.learned.poses import SMALL, TrainPoseSampler


def _inside(world, x, y) -> bool:
    x0, y0, x1, y1 = world.regions["building"][0]
    return x0 <= x <= x1 and y0 <= y <= y1


def test_indoor_training_poses_stay_mostly_in_the_rooms():
    world = world_for(1000, "indoor", scale=0.4)
    train = TrainPoseSampler(world, np.random.default_rng(0))
    uniform = PoseSampler(world, np.random.default_rng(0))
    n = 200
    tin = np.mean([_inside(world, *train.base()[:2]) for _ in range(n)])
    uin = np.mean([_inside(world, *uniform.base()[:2]) for _ in range(n)])
    assert tin > 0.7 and tin > uin + 0.3, (tin, uin)
    for _ in range(50):                      # every pose is a free robot pose
        x, y, _th, _aim = train.base()
        assert world.free(x, y, 0.3)


def test_aimed_views_favour_small_classes_and_pitch_stays_in_the_mount_range():
    world = world_for(1000, "indoor", scale=0.4)
    s = TrainPoseSampler(world, np.random.default_rng(1))
    picks = [s._target().cls for _ in range(600)]
    share_small = np.mean([c in SMALL for c in picks])
    insts = [i.cls for i in s._all]
    assert share_small > np.mean([c in SMALL for c in insts]), (share_small, insts)
    assert "cushion" in picks
    for _ in range(50):
        R, _t = s.camera()
        pitch = np.degrees(np.arcsin(-R[2, 2]))        # the optical axis' downward angle
        assert -1e-6 <= pitch <= 20.0 + 1e-6


def test_close_views_stand_within_the_judges_range_of_what_they_face():
    world = world_for(1000, "indoor", scale=0.4)
    s = TrainPoseSampler(world, np.random.default_rng(2), close=1.0)
    aimed = walls = 0
    for _ in range(60):
        x, y, th, aim = s.base()
        assert world.free(x, y, 0.3)
        if aim is not None:                  # an object 0.45-1.3 m away, faced
            aimed += 1
            assert 0.45 <= aim[1] <= 1.3
        else:                                # a wall or furniture straight ahead, 0.35-1.3 m
            walls += 1
            hit = s._blocked_ahead(x, y, th, 1.3)
            assert hit is not None and 0.35 <= hit < 1.3
    assert aimed > 10 and walls > 10, (aimed, walls)
