"""grove_rl: GROVE rewards (Pose2CLIP + LLM) and PPO in MuJoCo."""
