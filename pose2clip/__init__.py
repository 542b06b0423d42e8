"""pose2clip: GROVE's Pose2CLIP, a fast map from human poses to CLIP image space."""

__version__ = "0.1.0"
