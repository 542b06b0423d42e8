"""The bound on every reward value an optimised reward may give (``|r| <= MAX_ABS_REWARD``).

The sandbox refuses LLM-written results beyond it (``grove_rl.llm.sandbox``) and the GROVE reward
drops any R_L that goes past it: a finite value as large as 3e38 turned PPO's losses to nan, and a
constant 1e20 trained with an infinite value loss.
"""

#: The largest magnitude of a reward value (the total and each component, per environment).
MAX_ABS_REWARD = 1e4
