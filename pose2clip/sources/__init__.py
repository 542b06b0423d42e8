"""Motion readers (AMASS, Motion-X, BVH, ASF/AMC, poselib SkeletonMotion, canonical pose files),
rig recognition and retargeting of mocap skeletons onto SMPL behind a plausibility gate; each
reader returns canonical pose sequences."""
