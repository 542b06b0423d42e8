"""The reward design problem loop (RDP) of GROVE: ask the LLM for a new R_L when R_V says it is not working.

Every environment step, ``F`` = the mean of R_V over the parallel environments. When ``F`` has
dropped ``drops`` times in a row (each value below the one before; 8 by default) and the last
value is below ``threshold`` (0.1), and at least ``cooldown_steps`` environment steps (the
global step: one vector step of N environments is N) have passed since the last regeneration,
the LLM is asked for a new R_L, with feedback saying what happened (the F values, the
instruction, the code in use and its components' means) and the code in use.

The new code goes through the sandbox; a refusal goes back to the LLM as feedback for one more
try (``attempts`` in all). Training keeps the last good R_L (or R_V alone) when every try is
refused or the LLM fails. Each regeneration is one event (global step, the F values, status,
reason, the old and the new code) appended to :attr:`GroveReward.events`, which training writes
to ``reward_events.jsonl``. ``max_regenerations`` bounds the LLM requests of a run.

:class:`DropRule` is the firing rule alone (a pure function of the F sequence), so it can be
checked on a scripted sequence.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from grove_rl.rewards.grove import GroveReward, LLMReward
from grove_rl.rewards.options import RDPOptions


class DropRule:
    """The firing rule: ``drops`` consecutive drops of F, the last F below ``threshold``, past the cool-down.

    A drop is a value strictly below the one before; any other value (equal or higher) restarts
    the count. Firing restarts the count too, and starts the cool-down: the next firing needs
    ``drops`` new drops and at least ``cooldown`` further steps (each ``update`` counts ``steps``:
    the environment steps of that vector step). The first firing needs no cool-down.
    """

    def __init__(self, drops: int = 8, threshold: float = 0.1, cooldown: int = 0) -> None:
        self.drops, self.threshold, self.cooldown = drops, threshold, cooldown
        self.count = 0
        self.previous: float | None = None
        self.since_fire: int | None = None  # steps since the last firing (None: never fired)

    def update(self, f: float, steps: int = 1) -> bool:
        """Take the step's F (after ``steps`` environment steps); True when a regeneration should happen now."""
        self.count = self.count + 1 if self.previous is not None and f < self.previous else 0
        self.previous = f
        if self.since_fire is not None:
            self.since_fire += steps
        cooled = self.since_fire is None or self.since_fire >= self.cooldown
        if self.count >= self.drops and f < self.threshold and cooled:
            self.count, self.since_fire = 0, 0
            return True
        return False


#: Asks for a reward: ``(feedback, previous_code) -> code``; raises on an LLM failure.
CodeSource = Callable[[str | None, str | None], str]
#: Compiles code in the sandbox: ``code -> RewardFn``; raises the sandbox's error on a refusal.
Compiler = Callable[[str], object]


class RewardDesignLoop:
    """The RDP over a :class:`GroveReward`: a training step callback.

    Args:
        reward: the GROVE reward (its R_V gives F; its R_L is replaced).
        ask: the LLM: ``(feedback, previous_code) -> code`` (``RewardWriter.generate`` bound to the
            instruction and embodiment).
        compile: the sandbox: ``code -> compiled reward``.
        instruction: the instruction, for the feedback.
        options: the rule and its bounds.
        refusal_types: exceptions that mean "the sandbox refused this code" (their message is the
            reason sent back to the LLM); any other exception from ``ask`` or ``compile`` counts as
            an LLM failure.
    """

    def __init__(self, reward: GroveReward, ask: CodeSource, compile: Compiler, instruction: str,
                 options: RDPOptions | None = None, refusal_types: tuple[type[BaseException], ...] = ()) -> None:
        if reward.semantic is None:
            raise ValueError("RDP: F is the mean semantic reward R_V; give a semantic reward (--pose2clip or --rv render)")
        self.reward, self.ask, self.compile = reward, ask, compile
        self.instruction = instruction
        self.options = options or RDPOptions()
        self.refusal_types = refusal_types
        self.rule = DropRule(self.options.drops, self.options.threshold, self.options.cooldown_steps)
        self.recent: deque[float] = deque(maxlen=self.options.drops + 1)
        self.regenerations = 0
        self._last_step: int | None = None

    def on_step(self, global_step: int, env: object = None, done: object = None) -> None:
        """After each environment step: update F and regenerate R_L when the rule fires (a ``TrainCallback``)."""
        if self.reward.last_r_v is None:
            return
        f = float(self.reward.last_r_v.mean())
        self.recent.append(f)
        steps = 1 if self._last_step is None else max(1, global_step - self._last_step)
        self._last_step = global_step
        if self.rule.update(f, steps) and self.regenerations < self.options.max_regenerations:
            self.regenerations += 1
            self.regenerate(global_step)

    def on_update(self, update: int, global_step: int) -> None:
        """Nothing to do per update (a ``TrainCallback``)."""

    def close(self) -> None:
        """Nothing to release (a ``TrainCallback``)."""

    def feedback(self) -> str:
        """What the LLM is told: the F values, the rule, the components of the reward in use."""
        values = ", ".join(f"{v:.3f}" for v in self.recent)
        terms = self.reward.last_terms
        components = ", ".join(f"{k[4:]} = {v:.3f}" for k, v in terms.items() if k.startswith("r_l/"))
        lines = [
            f"Training with this reward is not achieving the instruction \"{self.instruction}\".",
            f"The semantic score of the agent's pose against the instruction (mean over the environments, "
            f"per step) fell {self.options.drops} times in a row and is below {self.options.threshold:g}: "
            f"the last values were {values}.",
        ]
        if components:
            lines.append(f"Mean values of your reward's components at the last step: {components}.")
        if self.reward.last_failure is not None:
            lines.append(f"An earlier reward of yours failed while training and was dropped: {self.reward.last_failure}")
        lines.append("Write an improved reward function that captures the essence of the instruction.")
        return "\n".join(lines)

    def regenerate(self, global_step: int) -> None:
        """Ask for a new R_L, compile it, use it if the sandbox accepts it; log one event either way."""
        old = self.reward.llm
        old_code = old.code if old is not None else None
        new, outcome = request_reward(self.ask, self.compile, self.feedback(), old_code, self.options.attempts,
                                      self.refusal_types)
        if new is not None:
            self.reward.set_llm(new)
            self.reward.last_failure = None
        in_use = "new" if new is not None else ("previous R_L" if self.reward.llm is not None else "R_V alone")
        self.reward.events.append({"event": "rdp_regeneration", "global_step": global_step, "F": list(self.recent),
                                   "old_code": old_code, **outcome, "in_use": in_use})


def request_reward(ask: CodeSource, compile: Compiler, feedback: str | None, previous: str | None, attempts: int,
                   refusal_types: tuple[type[BaseException], ...] = ()) -> tuple[LLMReward | None, dict]:
    """Ask for reward code and compile it, sending a sandbox refusal back as feedback, ``attempts`` times at most.

    Returns the accepted reward (None if none) and what happened: ``status`` (``accepted``,
    ``refused``: every try refused, ``llm_failed``: the LLM or the compiler failed otherwise),
    ``reasons`` (one per failed try, and the reasons of the LLM requests retried on the way, read
    from ``ask.retries()`` where ``ask`` has it) and ``new_code`` (the last code received, or None).
    """
    outcome: dict = {"status": None, "reasons": [], "new_code": None}
    retries: Callable[[], list[str]] | None = getattr(ask, "retries", None)
    for attempt in range(1, attempts + 1):
        try:
            code = ask(feedback, previous)
        except Exception as err:  # the LLM failed (LLMError, a network error): nothing to compile
            outcome["status"] = "llm_failed"
            outcome["reasons"].append(f"{type(err).__name__}: {err}")
            return None, outcome
        if retries is not None:
            outcome["reasons"].extend(f"LLM request retried: {reason}" for reason in retries())
        outcome["new_code"] = code
        try:
            compiled = compile(code)
        except refusal_types as err:
            outcome["status"] = "refused"
            outcome["reasons"].append(str(err))
            feedback = (f"The sandbox refused your code (try {attempt} of {attempts}): {err}\n"
                        "Fix it and return the whole function.")
            previous = code
            continue
        except Exception as err:
            outcome["status"] = "llm_failed"
            outcome["reasons"].append(f"{type(err).__name__}: {err}")
            return None, outcome
        outcome["status"] = "accepted"
        return LLMReward(compiled, code), outcome
    return None, outcome


__all__ = ["DropRule", "RDPOptions", "RewardDesignLoop", "request_reward"]
