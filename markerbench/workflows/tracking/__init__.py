"""Multi-marker tracking over video: ROI prediction, association, PnP pose, CLEAR-MOT metrics."""

from markerbench.workflows.tracking.metrics import TrackingScorer
from markerbench.workflows.tracking.pose import Pose, solve_pose
from markerbench.workflows.tracking.run import track
from markerbench.workflows.tracking.tracker import Scene, Tracker, TrackerConfig

__all__ = ["Pose", "Scene", "Tracker", "TrackerConfig", "TrackingScorer", "solve_pose", "track"]
