"""A training run as ``grove train`` assembles it: the reward hook and callbacks from the reward flags
(``reward_setup``), and a PPO run on the env its config names (``train``: ``train_from_config``).

It sits above the rewards, the LLM client and sandbox, and the env factory, which it joins.
"""
