"""The prompt that asks an LLM for a reward function: the GROVE paper's seven parts.

``build_messages`` returns chat-completions messages: a system message (the role) and a user
message with the goal, the environment, the agent's bodies, the code template, the design
principles and the instruction, each under a ``## <part>`` heading (``PROMPT_PARTS``). With
``feedback`` (the sandbox's refusal reason, or training statistics) the messages go on with the
previous code as the assistant's answer and the feedback as a new user turn asking for a
corrected version.

The facts come from their owners: the frames and state tensors from
``grove_rl.rewards.describe.describe_embodiment``, the argument shapes, signature and template from
``grove_rl.llm.api``, the allowed torch functions from ``grove_rl.llm.sandbox.ALLOWED_TORCH``.
"""

from __future__ import annotations

from grove_rl.llm.api import FUNCTION_NAME, PARAMETER_DOCS, constants_for, template
from grove_rl.llm.sandbox import ALLOWED_TORCH, SANDBOX_RULES
from grove_rl.rewards.describe import describe_embodiment

#: The seven parts, in order; each is a ``## <part>`` heading of the prompt.
PROMPT_PARTS: tuple[str, ...] = (
    "Role", "Goal", "Environment", "Bodies", "Code template", "Design principles", "Instruction",
)


def _allowed_torch_rule() -> str:
    """The design principle that names the torch functions the sandbox lets reward code call."""
    names = ", ".join(f"torch.{name}" for name in sorted(ALLOWED_TORCH))
    return (f"Use only the arguments, the constants above, Python arithmetic and comparisons, and these "
            f"torch functions: {names}.")


def _section(part: str, body: str) -> str:
    """One part of the prompt under its heading."""
    return f"## {part}\n{body.strip()}\n"


def _fenced(code: str) -> str:
    """``code`` in a python code fence."""
    return f"```python\n{code.rstrip()}\n```"


def build_messages(embodiment: str, instruction: str, feedback: str | None = None,
                   previous_code: str | None = None, *,
                   max_episode_steps: int | None = None) -> list[dict[str, str]]:
    """Chat messages asking for ``compute_reward`` for ``instruction`` on ``embodiment``.

    Args:
        embodiment: a registered embodiment name (``grove envs`` lists them).
        instruction: the skill in words, e.g. ``"raise both arms"``.
        feedback: why the previous reward failed (a sandbox refusal, training statistics);
            with ``previous_code`` it follows that code as a new request for a correction.
        previous_code: the code the feedback is about; needs ``feedback``.
        max_episode_steps: the episode length to state (``None``: the embodiment's).

    Returns:
        ``[{"role": ..., "content": ...}, ...]`` in the chat-completions format; roles
        alternate after the system message, as strict chat templates require.

    Raises:
        ValueError: an empty instruction or feedback, or ``previous_code`` without feedback.
        KeyError: an unknown embodiment.
    """
    if not instruction or not instruction.strip():
        raise ValueError("instruction: expected a non-empty sentence, found an empty one")
    if feedback is not None and not feedback.strip():
        raise ValueError("feedback: expected the reason the previous reward failed, found an empty string")
    if previous_code is not None and feedback is None:
        raise ValueError("previous_code: given without feedback; a correction needs the reason")
    constants = constants_for(embodiment, max_episode_steps)
    arguments = "\n".join(f"- `{name}`: {doc}" for name, doc in PARAMETER_DOCS.items())
    names = constants.as_names()
    system = _section(PROMPT_PARTS[0], (
        "You are a reward engineer for reinforcement learning in physics simulation. You write reward "
        "functions in Python with PyTorch that teach a simulated agent a skill described in words."))
    goal = (
        f"Write the reward function `{FUNCTION_NAME}` for the instruction below: high when the agent does "
        "what the instruction says, low when it does not. It runs every control step on a batch of N "
        "parallel environments and is one term of the training reward: a vision-language reward already "
        "judges how the motion looks, so yours adds the precise physical constraints the instruction "
        "implies (heights, distances, directions, angles, speeds).")
    environment = (
        f"{describe_embodiment(embodiment, constants.episode_steps)}\n\n"
        f"`{FUNCTION_NAME}` receives no `state` object: it receives these tensors as its arguments "
        "(`pos` is `state.pos`, and so on), torch float32, world frame:\n"
        f"{arguments}\n"
        "For `state.index(name)` use `BODY[name]`; for a body's local axes rotate by its quaternion "
        "in `quat`.\n"
        f"Constants already defined: `BODY` (below), `NUM_BODIES = {names['NUM_BODIES']}`, "
        f"`DT = {names['DT']:g}` (control step, s), `EPISODE_STEPS = {names['EPISODE_STEPS']}`; "
        "`torch` is already imported.")
    bodies = (
        "The agent's bodies by name and index along the B axis of `pos`, `quat`, `lin_vel` and "
        f"`ang_vel`:\nBODY = {names['BODY']!r}")
    code_template = (
        "Complete this template; keep the signature exactly as it is (the example term shows the "
        f"shape of the code, not the task):\n{_fenced(template(next(iter(constants.body_index))))}")
    principles = "\n".join(f"{i}. {rule}" for i, rule in enumerate((
        "Other reward components already keep the agent upright and moving; do not reward standing, "
        "staying alive or small actions. Capture only the essence of the instruction.",
        "Transform each term into a bounded range (for example `torch.exp(-error / temperature)`) and "
        "give each transformed term its own named temperature variable (`temperature_<term> = ...`).",
        "Return the total of shape (N,) and a dict of its components by name, each (N,): "
        "`return total, {\"name\": component, ...}`.",
        "Work on whole batches with tensor operations: no loops over environments or bodies, no "
        "printing, no state kept between calls; keep values finite (guard divisions and square roots).",
        _allowed_torch_rule(),
        SANDBOX_RULES + " No access to files, the network or Python internals: such code is refused.",
    ), start=1))
    task = (
        f"{instruction.strip()}\n\n"
        f"Answer with one ```python code block holding the complete `{FUNCTION_NAME}` and nothing "
        "else, and no other code block.")
    if feedback is not None and previous_code is None:
        task += ("\n\nFeedback on an earlier reward function for this instruction, to take into account:\n"
                 f"{feedback.strip()}")
    user = "\n".join(_section(part, body) for part, body in zip(
        PROMPT_PARTS[1:], (goal, environment, bodies, code_template, principles, task)))
    messages = [{"role": "system", "content": system}, {"role": "user", "content": user}]
    if previous_code is not None:
        messages.append({"role": "assistant", "content": _fenced(previous_code)})
        messages.append({"role": "user", "content": (
            f"This reward function was tried and got this feedback:\n{feedback.strip()}\n\n"
            "Write a corrected version that addresses it, with the same signature and design principles, "
            "as one ```python code block.")})
    return messages
