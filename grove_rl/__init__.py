"""grove_rl: GROVE rewards (Pose2CLIP + LLM) and PPO in MuJoCo."""

from grove_rl.gl import prepare_gl

prepare_gl()
