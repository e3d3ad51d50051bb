"""Messages the planner tests feed: odometry at a pose and a task embedding (4-d, relevance comes
from the grids the tests build, not from the embedding)."""
import numpy as np

from atlas_flow.messages import NDArray
from operators.msgs import Odometry, Pose, TaskEmbedding


def odom(x, y, th=0.0):
    return Odometry(pose=Pose(t=[x, y, 0.0]), x=x, y=y, theta=th)


def task(text):
    e = NDArray.of(np.ones(4, np.float32) / 2)
    return TaskEmbedding(text=text, embedding=e, negatives=NDArray.of(np.zeros((0, 4), np.float32)),
                         pca_mean=NDArray.of(np.zeros(4, np.float32)), pca_components=NDArray.of(np.eye(4, dtype=np.float32)))
