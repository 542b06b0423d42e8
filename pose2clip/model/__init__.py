"""The Pose2CLIP model, its training and its checkpoints."""
