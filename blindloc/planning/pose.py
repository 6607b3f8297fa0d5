"""Where a localized robot stands, as a ROS ``geometry_msgs/PoseWithCovarianceStamped``.

The closed loop's final belief hands the robot on to a navigation stack: Nav2's AMCL starts
from a message on ``/initialpose``. Position: the mean of the belief over the cells'
midpoints; its covariance: their spread plus each cell's own length (uniform along it).
Orientation: the last commanded heading plus the estimated heading error, its variance the
error's. The message is YAML, as ``ros2 topic pub`` takes it.
"""

from __future__ import annotations

import math

import numpy as np
import yaml
from numpy.typing import NDArray

from blindloc.geometry.cells import Cells


def pose_covariance(belief: NDArray[np.float64], cells: Cells
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the mean position (metres) and its 2 x 2 covariance under a cell belief."""
    p = np.asarray(belief, dtype=np.float64) / float(np.sum(belief))
    mean = p @ cells.mid
    d = cells.mid - mean
    cov = (d * p[:, None]).T @ d
    t = cells.end - cells.start
    t = t / np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-12)[:, None]
    # A robot anywhere along its cell: variance length^2 / 12 along the cell's direction.
    cov += ((t * (p * cells.length**2 / 12)[:, None]).T @ t)
    return mean, cov


def pose_message(belief: NDArray[np.float64], cells: Cells, heading: float,
                 heading_mean: float, heading_var: float, stamp: float = 0.0) -> str:
    """Return the pose as a ``geometry_msgs/PoseWithCovarianceStamped`` in YAML.

    Parameters
    ----------
    belief : ndarray of shape (m,)
        P(cell) at the end.
    cells : Cells
        The cells.
    heading : float
        The last commanded heading, radians.
    heading_mean, heading_var : float
        The estimated heading error's mean (radians) and variance.
    stamp : float
        Seconds since the epoch (0: let the receiver stamp it).
    """
    mean, cov = pose_covariance(belief, cells)
    yaw = math.remainder(heading + heading_mean, 2 * math.pi)
    c = np.zeros((6, 6))
    c[:2, :2] = cov
    c[5, 5] = heading_var
    secs = int(stamp)
    doc = {"header": {"stamp": {"sec": secs, "nanosec": int(round((stamp - secs) * 1e9))},
                      "frame_id": "map"},
           "pose": {"pose": {"position": {"x": round(float(mean[0]), 6),
                                          "y": round(float(mean[1]), 6), "z": 0.0},
                             "orientation": {"x": 0.0, "y": 0.0,
                                             "z": round(math.sin(yaw / 2), 9),
                                             "w": round(math.cos(yaw / 2), 9)}},
                    "covariance": [float(f"{v:.6g}") for v in c.ravel()]}}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
