"""``compile_reward``: checked, dry-run reward code as a ``RewardFn``; ``SandboxedReward`` and its failures."""

from __future__ import annotations

from collections.abc import Mapping

import torch

from grove_rl.envs.body_state import BodyState
from grove_rl.llm.api import PARAMETERS, RewardConstants, reward_arguments
from grove_rl.llm.sandbox.calls import RewardProcess
from grove_rl.llm.sandbox.dryrun import DryRunLimits, DryRunReport, dry_run
from grove_rl.llm.sandbox.policy import SandboxError, check_code

Shapes = tuple[torch.Size, ...]


class RewardFailure(SandboxError):
    """A compiled reward failed at a call after its dry run; it refuses every later call with the same reason."""


class SandboxedReward:
    """Reward code that passed the check and the dry run, callable as a ``grove_rl.envs.RewardFn``.

    ``reward(state, action)`` is the total ``(N,)``; ``evaluate`` gives the total and the
    components (a dict, empty when the code returns a bare tensor) from one call;
    ``components`` only the dict. Every call runs in the reward's own process (``calls.py``:
    a copy of the arguments, the dry run's memory limit, ``limits.call_seconds`` per call) and
    its result is checked there and again here (shape ``(N,)``, floating, finite, within
    ``MAX_ABS_REWARD``); the result comes back on the arguments' device, as float32 (float64
    when the code returns float64). A batch of a shape not seen before is first dry-run (the same
    limits), so every shape the code ever runs on has passed one. The first failure (an
    exception in the code, a wrong, non-finite or too large result, a call past its time or
    memory, a new shape refused) raises ``RewardFailure`` and is kept in ``failure``: every later
    call raises it again at once, so a trainer catches it once, keeps its last good reward and
    sends the reason back to the LLM.

    Attributes:
        code: the source as given.
        constants: the embodiment's constants it runs with.
        limits: the dry-run limits.
        report: the first dry run's report.
        failure: why the reward refuses itself, or None while it is good.
        calls: how many calls succeeded.
    """

    def __init__(self, code: str, constants: RewardConstants, limits: DryRunLimits, report: DryRunReport) -> None:
        self.code = code
        self.constants = constants
        self.limits = limits
        self.report = report
        self.failure: str | None = None
        self.calls = 0
        self._process = RewardProcess(code, _plain_constants(constants), limits)
        self._device = torch.device("cpu")
        self._shapes: set[Shapes] = {tuple(torch.Size(s) for s in report.shapes)}

    @property
    def batch_shapes(self) -> frozenset[tuple[int, ...]]:
        """The ``pos`` shapes ``(N, B, 3)`` the code has been dry-run on."""
        return frozenset(tuple(shapes[0]) for shapes in self._shapes)

    def __call__(self, state: BodyState, action: torch.Tensor) -> torch.Tensor:
        """The total reward ``(N,)`` of a batch of states and the actions just applied."""
        return self.evaluate_arguments(reward_arguments(state, action))[0]

    def evaluate(self, state: BodyState, action: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The total ``(N,)`` and the components ``{name: (N,)}`` of one call."""
        return self.evaluate_arguments(reward_arguments(state, action))

    def components(self, state: BodyState, action: torch.Tensor) -> dict[str, torch.Tensor]:
        """The components ``{name: (N,)}`` (empty when the code returns a bare tensor)."""
        return self.evaluate_arguments(reward_arguments(state, action))[1]

    def evaluate_arguments(self, arguments: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``evaluate`` on ``compute_reward``'s keyword arguments (``grove_rl.llm.api.reward_arguments``).

        Raises:
            RewardFailure: this call or an earlier one failed (see the class docstring).
        """
        self.start_arguments(arguments)
        return self.finish()

    def start(self, state: BodyState, action: torch.Tensor) -> None:
        """Send a call to the reward's process and return at once; :meth:`finish` gives its result.

        The GROVE reward starts R_L before it computes R_V, so both run at the same time.
        """
        self.start_arguments(reward_arguments(state, action))

    def start_arguments(self, arguments: Mapping[str, torch.Tensor]) -> None:
        """:meth:`start` on ``compute_reward``'s keyword arguments (a new shape is dry-run first, here)."""
        if self.failure is not None:
            raise RewardFailure(self.failure)
        shapes = tuple(arguments[name].shape for name in PARAMETERS)
        if shapes not in self._shapes:
            self._dry_run_shape(arguments, shapes)
        arrays = {name: arguments[name].detach().to("cpu").contiguous().numpy() for name in PARAMETERS}
        try:
            self._process.send(arrays, shapes[0][0])
        except SandboxError as error:
            raise self._fail(error.reason) from None
        self._device = arguments["pos"].device

    def finish(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The total ``(N,)`` and the components of the call :meth:`start` sent."""
        try:
            values, names = self._process.receive()
        except SandboxError as error:
            raise self._fail(error.reason) from None
        rows = torch.from_numpy(values).to(self._device)
        self.calls += 1
        return rows[0], dict(zip(names, rows[1:]))

    def close(self) -> None:
        """End the reward's process (a later call starts a new one)."""
        self._process.close()

    def _dry_run_shape(self, arguments: Mapping[str, torch.Tensor], shapes: Shapes) -> None:
        """Dry-run the code on this call's own arguments, a batch shape it has not run on yet."""
        try:
            dry_run(self.code, self.constants.as_names(), {n: arguments[n] for n in PARAMETERS}, self.limits)
        except SandboxError as error:
            raise self._fail(f"on a batch of shape {tuple(shapes[0])}: {error.reason}") from None
        self._shapes.add(shapes)

    def _fail(self, reason: str) -> RewardFailure:
        """Remember the first failure, end the process; the exception to raise."""
        self.failure = f"call {self.calls + 1}: {reason}"
        self._process.close()
        return RewardFailure(self.failure)

    def __repr__(self) -> str:
        state = "good" if self.failure is None else f"failed ({self.failure})"
        return f"SandboxedReward({state}, {self.calls} calls, components {sorted(self.report.means)})"


def compile_reward(code: str, constants: RewardConstants, sample_args: Mapping[str, torch.Tensor], *,
                   limits: DryRunLimits | None = None) -> SandboxedReward:
    """Check ``code``, dry-run it on ``sample_args`` in a limited child process, return it as a reward.

    Args:
        code: the text of a ``compute_reward`` (untrusted).
        constants: the embodiment's constants (``grove_rl.llm.api.constants_for``).
        sample_args: the keyword arguments of one batch (``reward_arguments(env.body_state(), action)``);
            give a batch of the training size: the dry run vouches for the shapes it ran on, and
            any other shape is dry-run again when first met.
        limits: the dry run's time and memory budget (default ``DryRunLimits()``).

    Raises:
        SandboxError: the code is refused; ``reason`` says why in one sentence.
        ValueError: ``sample_args`` are not the arguments of ``compute_reward``.
    """
    if set(sample_args) != set(PARAMETERS):
        raise ValueError(f"sample_args must have exactly the keys {list(PARAMETERS)}, got {sorted(sample_args)}")
    for name in PARAMETERS:
        value = sample_args[name]
        if not isinstance(value, torch.Tensor) or value.ndim < 1 or value.shape[0] != sample_args["pos"].shape[0]:
            raise ValueError(f"sample_args[{name!r}] must be a tensor with the batch size along dim 0")
    limits = limits or DryRunLimits()
    check_code(code)  # quick refusals without a child process
    ordered = {name: sample_args[name] for name in PARAMETERS}
    report = dry_run(code, constants.as_names(), ordered, limits)
    return SandboxedReward(code, constants, limits, report)


def _plain_constants(constants: RewardConstants) -> dict[str, object]:
    """The constants as plain data (``BODY`` a dict), for the reward's process."""
    return {k: dict(v) if isinstance(v, Mapping) else v for k, v in constants.as_names().items()}
