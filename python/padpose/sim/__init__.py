"""The pad world: renders of what the downward camera sees, with exact truth."""
from .render import Ground, render_frame, pose_from_attitude, project_points, pad_truth  # noqa: F401
