"""The GROVE reward: R = w_V R_V + w_L R_L (+ an optional alive bonus and action cost), every term logged.

``R_V`` is a semantic reward (:mod:`grove_rl.rewards.semantic`: Pose2CLIP, or render + CLIP);
``R_L`` an LLM-written reward compiled by the sandbox (``grove_rl.llm.sandbox``), or a reward
written by hand and compiled the same way (``--reward-code FILE``). Either may be absent:

| ablation (paper's table) | R_V | R_L | RDP |
|---|---|---|---|
| VLM only | render + CLIP | none | no |
| LLM only | computed for F only (weight 0) with RDP, else none | yes | with or without |
| Pose2CLIP only | Pose2CLIP | none | no |
| Pose2CLIP + LLM | Pose2CLIP | yes | with or without |

Defaults: ``w_V = 1``, ``w_L = 1``, alive bonus 0, action cost 0 (see
:class:`grove_rl.rewards.options.GroveOptions`). After each call :attr:`GroveReward.last_terms`
holds the batch means of every term (``r_v``, ``r_l``, the weighted parts, the alive bonus, the
action cost as subtracted and each R_L component as ``r_l/NAME``; the total is the reward
training logs anyway) and
:attr:`GroveReward.last_r_v` the per-environment R_V (the RDP's F is its mean).

An R_L that fails while training (raises, overruns its time or memory, returns non-finite values
or values beyond ``MAX_ABS_REWARD`` on a state its dry run did not meet) is dropped for the
previous good one, or for none (R_V alone); the swap is kept in :attr:`GroveReward.events` with
the reason (training prints each event, :func:`event_line`), and training goes on. At most
``MAX_HISTORY`` R_Ls are kept (the one in use and the fall-backs before it); older ones are closed.
A sandboxed R_L's call is sent before R_V is computed and collected after, so the two overlap.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import torch

from grove_rl.envs.batched import RewardFn
from grove_rl.envs.body_state import BodyState
from grove_rl.rewards.bound import MAX_ABS_REWARD
from grove_rl.rewards.options import GroveOptions

#: Columns every GROVE run logs per update (NaN where a term is absent).
TERM_NAMES: tuple[str, ...] = ("r_v", "r_l", "weighted_r_v", "weighted_r_l", "alive", "action_cost")
#: Most R_Ls kept: the one in use and the fall-backs before it.
MAX_HISTORY = 3


@dataclass(frozen=True)
class LLMReward:
    """An R_L: the compiled reward (a sandboxed ``RewardFn``) and the code it came from."""

    reward: RewardFn
    code: str


def llm_terms(reward: RewardFn, state: BodyState, action: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The total (N,) and the components of an R_L: ``(total, {name: (N,)})`` from a sandboxed reward.

    A reward with ``evaluate(state, action) -> (total, components)`` (the sandbox's) is called
    once; any other ``RewardFn`` gives its total and no components.
    """
    evaluate: Callable[..., Any] | None = getattr(reward, "evaluate", None)
    if evaluate is not None:
        total, components = evaluate(state, action)
        return total, dict(components)
    return reward(state, action), {}


class GroveReward:
    """R = w_V R_V + w_L R_L + alive bonus - action cost, batched; a ``RewardFn`` whose terms are logged.

    Args:
        semantic: R_V, or None (no semantic term; then the RDP has no F).
        llm: the first R_L, or None (R_V alone until the RDP brings one).
        options: the weights.
        use_semantic: add ``w_V R_V`` to the total (False: R_V is computed for logging and the
            RDP's F only, the "LLM only with RDP" ablation).
        kind: the ``--reward`` this set-up serves (``grove``, ``semantic``, ``llm``), for ``describe``.
    """

    def __init__(self, semantic: RewardFn | None, llm: LLMReward | None = None,
                 options: GroveOptions | None = None, use_semantic: bool = True, kind: str = "grove") -> None:
        if semantic is None and llm is None:
            raise ValueError("GROVE reward: needs a semantic reward R_V, an LLM reward R_L, or both")
        self.semantic = semantic
        self.options = options or GroveOptions()
        self.use_semantic = use_semantic and semantic is not None
        self.history: list[LLMReward] = []  # the good R_Ls so far, the current one last
        if llm is not None:
            self.history.append(llm)
        self.events: list[dict[str, Any]] = []
        self.last_failure: str | None = None  # why the last R_L was dropped (for the next request to the LLM)
        self.last_terms: dict[str, float] = {}
        self.last_r_v: torch.Tensor | None = None
        self.term_names = TERM_NAMES
        self.kind = kind
        self.__name__ = "grove"

    def describe(self) -> dict[str, Any]:
        """The set-up, for the run's ``config.json``: the terms, their weights, the target, the first code."""
        return {
            "reward": self.kind, "semantic": getattr(self.semantic, "__name__", None) if self.semantic else None,
            "target": getattr(self.semantic, "label", None), "semantic_in_total": self.use_semantic,
            "llm_code": self.llm.code if self.llm else None, **asdict(self.options),
        }

    @property
    def llm(self) -> LLMReward | None:
        """The R_L in use (None: R_V alone)."""
        return self.history[-1] if self.history else None

    def set_llm(self, llm: LLMReward) -> None:
        """Use a new R_L from now on (the RDP's regeneration); the old one stays as a fall-back (``MAX_HISTORY``)."""
        self.history.append(llm)
        while len(self.history) > MAX_HISTORY:
            _close(self.history.pop(0))

    def __call__(self, state: BodyState, action: torch.Tensor) -> torch.Tensor:
        """The total reward (N,) on the CPU; records the terms (module docstring)."""
        n = state.pos.shape[0]
        total = torch.full((n,), float(self.options.alive_bonus))
        terms: dict[str, float] = {name: math.nan for name in TERM_NAMES}
        terms["alive"] = float(self.options.alive_bonus)
        if self.options.action_cost:
            cost = self.options.action_cost * action.detach().float().cpu().pow(2).mean(dim=1)
            total = total - cost
            terms["action_cost"] = float(cost.mean())
        started = self._start_llm(state, action)  # R_L computes in its own process while R_V is computed here
        if self.semantic is not None:
            r_v = self.semantic(state, action).detach().float().cpu()
            self.last_r_v = r_v
            terms["r_v"] = float(r_v.mean())
            if self.use_semantic:
                total = total + self.options.w_v * r_v
                terms["weighted_r_v"] = self.options.w_v * terms["r_v"]
        r_l, components = self._llm_value(state, action, started)
        if r_l is not None:
            total = total + self.options.w_l * r_l
            terms["r_l"] = float(r_l.mean())
            terms["weighted_r_l"] = self.options.w_l * terms["r_l"]
            terms.update({f"r_l/{name}": float(value.mean()) for name, value in components.items()})
        self.last_terms = terms
        return total

    def _start_llm(self, state: BodyState, action: torch.Tensor) -> LLMReward | None:
        """Start the R_L in use on this state if it can run apart (a sandboxed reward's ``start``); it, or None."""
        current = self.llm
        start: Callable[..., Any] | None = getattr(current.reward, "start", None) if current else None
        if start is None or not hasattr(current.reward, "finish"):
            return None
        try:
            start(state, action)
        except Exception:  # the failure is kept by the reward and raised again when it is called below
            return None
        return current

    def _llm_value(self, state: BodyState, action: torch.Tensor,
                   started: LLMReward | None = None) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """R_L (N,) and its components from the newest R_L that works on this state (None: none does);
        ``started``: the R_L whose call :meth:`_start_llm` sent."""
        while self.history:
            current = self.history[-1]
            try:
                if current is started:
                    started = None
                    total, components = current.reward.finish()
                else:
                    total, components = llm_terms(current.reward, state, action)
                total = torch.as_tensor(total).detach().float().cpu().reshape(-1)
                if total.shape != (state.pos.shape[0],):
                    raise ValueError(f"returned shape {tuple(total.shape)}, expected ({state.pos.shape[0]},)")
                if not float(total.abs().amax()) <= MAX_ABS_REWARD:  # nan fails too
                    raise ValueError(f"returned non-finite values or values beyond |r| <= {MAX_ABS_REWARD:g}")
                return total, {k: torch.as_tensor(v).detach().float().cpu().reshape(-1) for k, v in components.items()}
            except Exception as err:  # untrusted code: any failure drops it, training goes on
                _close(self.history.pop())
                self.last_failure = f"{type(err).__name__}: {err}"
                fallback = "the previous R_L" if self.history else ("R_V alone" if self.semantic else "no reward")
                self.events.append({"event": "llm_reward_failed", "reason": f"{type(err).__name__}: {err}",
                                    "dropped_code": current.code, "now": fallback})
                if not self.history and self.semantic is None:
                    raise RuntimeError(f"the LLM reward failed while training and there is no other reward: {err}") from err
        return None, {}


def _close(llm: LLMReward) -> None:
    """Release an R_L no longer kept (a sandboxed reward's process)."""
    close = getattr(llm.reward, "close", None)
    if close is not None:
        close()


def event_line(event: dict[str, Any]) -> str:
    """One console line for a reward event (``reward_events.jsonl`` holds it whole)."""
    kind, step = event.get("event"), event.get("global_step")
    at = f" at step {step}" if step is not None else ""
    reasons = event.get("reasons") or ([event["reason"]] if event.get("reason") else [])
    why = f"; reasons: {' | '.join(str(r)[:200] for r in reasons)}" if reasons else ""
    if kind == "llm_reward_failed":
        return f"R_L failed while training and was dropped, now {event.get('now')}{why}"
    if kind in ("rdp_regeneration", "initial_llm_reward"):
        what = "RDP regeneration" if kind == "rdp_regeneration" else "first R_L from the LLM"
        return f"{what}{at}: {event.get('status')}, in use: {event.get('in_use')}{why}"
    return f"reward event {kind}{at}"


__all__ = ["GroveOptions", "GroveReward", "LLMReward", "MAX_HISTORY", "TERM_NAMES", "event_line", "llm_terms"]
