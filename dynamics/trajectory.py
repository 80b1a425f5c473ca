"""The timed trajectory record shared by timing laws and trajectory planners."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Trajectory:
    """A sampled joint trajectory.

    Attributes:
        times: (k,) seconds, increasing, starting at 0.
        q: (k, n) joint angles, rad.
        qd: (k, n) joint velocities, rad/s.
        qdd: (k, n) joint accelerations, rad/s^2.
        tau: (k, n) joint torques, N·m (from inverse dynamics along the samples).
    """

    times: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.times[-1] - self.times[0])

    def to_dict(self) -> dict[str, list]:
        return {k: np.asarray(getattr(self, k)).tolist() for k in ("times", "q", "qd", "qdd", "tau")}

    @classmethod
    def from_dict(cls, d: dict) -> Trajectory:
        return cls(**{k: np.asarray(d[k], dtype=float) for k in ("times", "q", "qd", "qdd", "tau")})
