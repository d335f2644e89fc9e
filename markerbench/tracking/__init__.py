"""Multi-marker tracking over video: ROI prediction, association, PnP pose, CLEAR-MOT metrics."""

from .metrics import TrackingScorer
from .pose import Pose, solve_pose
from .run import track
from .tracker import Scene, Tracker, TrackerConfig

__all__ = ["Pose", "Scene", "Tracker", "TrackerConfig", "TrackingScorer", "solve_pose", "track"]
