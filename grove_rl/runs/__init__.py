"""A training run as ``grove train`` assembles it: the reward hook and callbacks from the reward flags.

It sits above the rewards, the LLM client and sandbox, and the env factory, which it joins.
"""
