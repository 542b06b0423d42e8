"""The 15-body humanoid (humanoid15): its definition, MJCF models, body map and simulator views.

- :mod:`pose2clip.humanoid.body`: what the humanoid is (bodies, parents, SMPL joints, MJCF paths,
  frames, head sphere), plain data; the pose encodings import it.
- :mod:`pose2clip.humanoid.body_map`: humanoid15 <-> canonical SMPL poses, from rotations and
  positions (no simulator state class): joint positions of the MJCF, SMPL local rotations, poses.
- :mod:`pose2clip.humanoid.views`: the simulator camera of the evaluation's sim methods.

Both the evaluation and grove_rl read the humanoid from here; nothing here imports either.
"""
