"""Data made for tests and benchmarks: procedural SMPL motion (with AMASS / Motion-X writers)
and synthetic CLIP teachers that write feature shards without rendering (random ones, or any
Pose2CLIP checkpoint's predictions, e.g. the GROVE authors' models)."""
