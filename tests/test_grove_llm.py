"""The LLM reward writer: prompt, code extraction, retries and cache, against a loopback server."""

from __future__ import annotations

import json
import logging
import re
import time

import pytest
from llm_server import Reply, scripted_server

from grove_rl.llm.api import FUNCTION_NAME, PARAMETERS, constants_for, reward_arguments, template
from grove_rl.llm.cache import CacheKey, RewardCodeCache, prompt_hash
from grove_rl.llm.client import (
    CodeExtractionError,
    LLMConfig,
    LLMError,
    RewardWriter,
    extract_code,
    load_reward_code,
)
from grove_rl.llm.prompt import PROMPT_PARTS, build_messages

SIGNATURE = f"def {FUNCTION_NAME}({', '.join(PARAMETERS)}):"

GOOD = f'''{SIGNATURE}
    hands = 0.5 * (pos[:, BODY["left_hand"], 2] + pos[:, BODY["right_hand"], 2])
    temperature_arms = 0.2
    arms = torch.exp(-torch.relu(pos[:, BODY["head"], 2] - hands) / temperature_arms)
    return arms, {{"arms": arms}}
'''
# Returns a scalar, not (N,): the sandbox's dry run refuses it, and the reason goes back.
BROKEN = f'''{SIGNATURE}
    return pos[:, BODY["left_hand"], 2].mean()
'''
HOSTILE = f'''import os
{SIGNATURE}
    os.system("rm -rf /")
    leak = ().__class__.__bases__[0].__subclasses__()
    return getattr(torch, "ex" + "p")(pos[:, 0, 2]), {{}}
'''
GARBAGE = "I am sorry, I cannot help with rewards today."


@pytest.mark.parametrize("embodiment", ["humanoid15", "ant", "cartpole", "anymal_c"])
def test_the_template_names_a_body_of_each_embodiment_and_the_sandbox_runs_it(embodiment):
    """Not humanoid-only: the template's example term reads the embodiment's first body, and it runs as given."""
    import torch

    from grove_rl.factory import make_vector_env
    from grove_rl.llm.sandbox import compile_reward

    constants = constants_for(embodiment)
    root = next(iter(constants.body_index))
    text = "\n".join(m["content"] for m in build_messages(embodiment, "stand tall"))
    assert template(root).strip() in text and f"BODY[{root!r}]" in text
    env = make_vector_env(embodiment, 2, nthread=0)
    env.reset(seed=0)
    state = env.body_state()
    reward = compile_reward(template(root), constants, reward_arguments(state, torch.zeros(2, env.model.nu)))
    expected = torch.exp(-torch.abs(state.pos[:, constants.body_index[root], 2] - 1.0) / 0.5)
    assert torch.allclose(reward(state, torch.zeros(2, env.model.nu)), expected)
    env.close()


def fenced(code: str, prose: str = "Here is the reward function:") -> str:
    """An answer the way chat models write one: prose, then the code in a python fence."""
    return f"{prose}\n\n```python\n{code}```\n\nThe temperature sets how sharp the term is."


def writer(server, tmp_path=None, **overrides) -> RewardWriter:
    """A writer for the scripted server with test-sized time-outs and back-off (no cache unless tmp_path)."""
    settings = dict(model="test-model", base_url=server.base_url, timeout_s=2.0, backoff_s=0.01,
                    max_attempts=3, cache_dir=None if tmp_path is None else tmp_path / "cache")
    settings.update(overrides)
    return RewardWriter(LLMConfig(**settings))


# ---- prompt -------------------------------------------------------------------------------------------

def test_prompt_has_the_seven_parts_in_order_with_bodies_signature_and_instruction():
    messages = build_messages("humanoid15", "raise both arms")
    assert [m["role"] for m in messages] == ["system", "user"]
    text = "\n".join(m["content"] for m in messages)
    positions = [text.find(f"## {part}\n") for part in PROMPT_PARTS]
    assert len(PROMPT_PARTS) == 7 and -1 not in positions and positions == sorted(positions)
    assert messages[0]["content"].startswith("## Role")
    for name, index in constants_for("humanoid15").body_index.items():
        assert f"'{name}': {index}" in text and f"{index} {name}" in text
    assert SIGNATURE in text and template("pelvis").strip() in text
    for name in PARAMETERS:
        assert f"- `{name}`: " in text
    instruction = text[text.index("## Instruction"):]
    assert "raise both arms" in instruction
    principles = text[text.index("## Design principles"):text.index("## Instruction")]
    for phrase in ("upright and moving", "essence of the instruction", "named temperature variable",
                   "dict of its components", "torch"):
        assert phrase in principles
    assert "z up" in text and "DT = 0.02" in text and "EPISODE_STEPS = 300" in text


def test_prompt_follows_the_embodiment_and_episode_length():
    text = "\n".join(m["content"] for m in build_messages("ant", "jump", max_episode_steps=120))
    assert "'front_left_foot': 3" in text and "left_hand" not in text.split("## Code template")[0]
    assert "EPISODE_STEPS = 120" in text and "at most 120 steps" in text


def test_prompt_lists_the_sandbox_whitelist_when_there_is_one():
    principles = build_messages("cartpole", "swing")[1]["content"].split("## Design principles")[1]
    try:
        from grove_rl.llm.sandbox import ALLOWED_TORCH
    except ImportError:
        assert "torch functions and reductions" in principles
    else:
        assert all(f"torch.{name}" in principles for name in ALLOWED_TORCH)


def test_feedback_asks_for_a_corrected_version_of_the_previous_code():
    reason = "the total has shape () but must be (N,) = (4,)"
    messages = build_messages("humanoid15", "raise both arms", feedback=reason, previous_code=BROKEN)
    assert [m["role"] for m in messages] == ["system", "user", "assistant", "user"]
    assert BROKEN.strip() in messages[2]["content"]
    assert reason in messages[3]["content"] and "corrected version" in messages[3]["content"]
    statistics = build_messages("humanoid15", "raise both arms", feedback="mean R_V fell to 0.04")
    assert [m["role"] for m in statistics] == ["system", "user"]
    assert "mean R_V fell to 0.04" in statistics[1]["content"].split("## Instruction")[1]


@pytest.mark.parametrize("kwargs, error", [
    (dict(instruction="  "), ValueError),
    (dict(instruction="x", previous_code=GOOD), ValueError),
    (dict(instruction="x", feedback=" "), ValueError),
    (dict(instruction="x", embodiment="octopus"), KeyError),
])
def test_prompt_refuses_bad_input(kwargs, error):
    kwargs.setdefault("embodiment", "humanoid15")
    with pytest.raises(error):
        build_messages(**kwargs)


# ---- code extraction ----------------------------------------------------------------------------------

def test_extraction_takes_the_fence_that_defines_the_function():
    assert extract_code(fenced(GOOD)) == GOOD
    unlabeled = f"Use `pos`.\n```\n{GOOD}```"
    assert extract_code(unlabeled) == GOOD
    two = f"Shapes:\n```text\npos (N, B, 3)\n```\n{fenced(GOOD)}"
    assert extract_code(two) == GOOD
    thinking = f"<think>\n```python\n{BROKEN}```\n</think>\n{fenced(GOOD)}"
    assert extract_code(thinking) == GOOD


def test_extraction_of_bare_code():
    helper = f"def clip01(x):\n    return torch.clamp(x, 0.0, 1.0)\n\n\n{GOOD}"
    assert extract_code(helper) == helper
    with_prose = f"Sure.\n{GOOD}\nThis rewards raised hands."
    assert extract_code(with_prose) == GOOD


@pytest.mark.parametrize("text, reason", [
    ("", "empty answer"),
    ("   \n", "empty answer"),
    (GARBAGE, "no definition of compute_reward"),
    ("```python\nx = 1\n```", "no code block defines compute_reward"),
    (fenced(GOOD) + fenced(BROKEN), "2 code blocks define compute_reward"),
    (f"```python\n{GOOD}\n{BROKEN}```", "defined 2 times"),
])
def test_extraction_refuses_answers_without_one_function(text, reason):
    with pytest.raises(CodeExtractionError, match=reason):
        extract_code(text)


def test_load_reward_code(tmp_path):
    plain = tmp_path / "reward.py"
    plain.write_text(GOOD)
    assert load_reward_code(plain) == GOOD
    answer = tmp_path / "answer.md"
    answer.write_text(fenced(HOSTILE))
    assert load_reward_code(answer) == HOSTILE
    with pytest.raises(FileNotFoundError, match="missing.py"):
        load_reward_code(tmp_path / "missing.py")
    empty = tmp_path / "notes.txt"
    empty.write_text(GARBAGE)
    with pytest.raises(ValueError, match=r"notes\.txt: expected one definition of compute_reward"):
        load_reward_code(empty)
    binary = tmp_path / "blob.py"
    binary.write_bytes(b"\xff\xfe\x00def")
    with pytest.raises(ValueError, match="UTF-8"):
        load_reward_code(binary)


# ---- the client against the loopback server ----------------------------------------------------------

def test_good_code_is_returned_from_the_request_the_prompt_describes():
    with scripted_server([fenced(GOOD)]) as server:
        code = writer(server, temperature=0.3).generate("raise both arms", "humanoid15")
    assert code == GOOD
    [request] = server.requests
    assert request["model"] == "test-model" and request["temperature"] == 0.3 and "n" not in request
    assert request["messages"] == build_messages("humanoid15", "raise both arms")


def test_code_with_an_error_is_fixed_after_feedback():
    reason = "compute_reward returned shape () but the total must be (N,) = (8,)"
    with scripted_server([fenced(BROKEN), fenced(GOOD, "Fixed: one value per environment.")]) as server:
        llm = writer(server)
        first = llm.generate("raise both arms", "humanoid15")
        second = llm.generate("raise both arms", "humanoid15", feedback=reason, previous_code=first)
    assert first == BROKEN and second == GOOD
    feedback_request = server.requests[1]["messages"]
    assert feedback_request[2] == {"role": "assistant", "content": f"```python\n{BROKEN.rstrip()}\n```"}
    assert feedback_request[3]["role"] == "user" and reason in feedback_request[3]["content"]


def test_hostile_code_comes_back_unchanged_as_text():
    with scripted_server([fenced(HOSTILE)]) as server:
        assert writer(server).generate("raise both arms", "humanoid15") == HOSTILE


def test_garbage_is_retried_then_fails_with_every_reason():
    script = [GARBAGE, "", Reply(content="```python\ndef f():\n    return 1\n```")]
    with scripted_server(script) as server:
        with pytest.raises(LLMError, match="no usable reward code after 3 attempts") as failure:
            writer(server).generate("raise both arms", "humanoid15")
    assert len(server.requests) == 3
    assert [re.sub(r":.*", "", r) for r in failure.value.attempts] == ["malformed answer"] * 3
    assert "no definition of compute_reward" in failure.value.attempts[0]
    assert "empty answer" in failure.value.attempts[1]
    assert "attempt 3: malformed answer: no code block defines compute_reward" in str(failure.value)


def test_malformed_responses_and_cut_off_answers_are_retried():
    script = [Reply(raw="<html>bad gateway</html>"), Reply(raw=json.dumps({"choices": []})),
              Reply(content=fenced(GOOD), finish_reason="length"), fenced(GOOD)]
    with scripted_server(script) as server:
        assert writer(server, max_attempts=4).generate("raise both arms", "humanoid15") == GOOD
    assert len(server.requests) == 4


def test_a_time_out_is_retried(caplog):
    with scripted_server([Reply(content=fenced(BROKEN), delay_s=3.0), fenced(GOOD)]) as server:
        start = time.monotonic()
        with caplog.at_level(logging.WARNING, logger="grove_rl.llm.client"):
            code = writer(server, timeout_s=0.3).generate("raise both arms", "humanoid15")
        elapsed = time.monotonic() - start
    assert code == GOOD and len(server.requests) == 2 and elapsed < 2.5
    assert "timed out after 0.3 s" in caplog.text
    with scripted_server([Reply(content=fenced(GOOD), delay_s=3.0)]) as server:
        with pytest.raises(LLMError, match="attempt 1: timed out after 0.2 s"):
            writer(server, timeout_s=0.2, max_attempts=1).generate("raise both arms", "humanoid15")


def test_server_errors_are_retried_then_succeed():
    with scripted_server([Reply(status=500), Reply(status=503), Reply(status=429), fenced(GOOD)]) as server:
        assert writer(server, max_attempts=4).generate("raise both arms", "humanoid15") == GOOD
    assert len(server.requests) == 4


def test_client_errors_fail_at_once():
    with scripted_server([Reply(status=401), fenced(GOOD)]) as server:
        with pytest.raises(LLMError, match="refused the request .*not retried.*401") as failure:
            writer(server).generate("raise both arms", "humanoid15")
    assert len(server.requests) == 1 and len(failure.value.attempts) == 1


def test_an_unreachable_server_is_retried_then_fails():
    with scripted_server([]) as server:
        base_url = server.base_url
    config = LLMConfig(model="m", base_url=base_url, timeout_s=1.0, backoff_s=0.01, max_attempts=2, cache_dir=None)
    with pytest.raises(LLMError, match="attempt 2: cannot reach"):
        RewardWriter(config).generate("raise both arms", "humanoid15")


def test_samples_ask_for_n_answers_and_keep_each_usable_one():
    other = GOOD.replace("temperature_arms = 0.2", "temperature_arms = 0.1")
    with scripted_server([Reply(content=[GARBAGE, fenced(GOOD), fenced(other)])]) as server:
        llm = writer(server, samples=3)
        assert llm.candidates("raise both arms", "humanoid15") == [GOOD, other]
    assert server.requests[0]["n"] == 3


def test_cache_hit_makes_no_request_and_another_model_or_instruction_misses(tmp_path):
    with scripted_server([fenced(GOOD), fenced(BROKEN), fenced(HOSTILE)]) as server:
        assert writer(server, tmp_path).generate("raise both arms", "humanoid15") == GOOD
        assert writer(server, tmp_path).generate("raise both arms", "humanoid15") == GOOD
        assert len(server.requests) == 1
        assert writer(server, tmp_path, model="other-model").generate("raise both arms", "humanoid15") == BROKEN
        assert writer(server, tmp_path).generate("wave", "humanoid15") == HOSTILE
        assert len(server.requests) == 3
        assert writer(server, tmp_path, model="other-model").generate("raise both arms", "humanoid15") == BROKEN
        assert len(server.requests) == 3
    files = sorted((tmp_path / "cache").glob("*.json"))
    assert len(files) == 3 and not list((tmp_path / "cache").glob("*.tmp"))
    entries = [json.loads(f.read_text()) for f in files]
    assert {(e["key"]["model"], e["key"]["instruction"]) for e in entries} == {
        ("test-model", "raise both arms"), ("other-model", "raise both arms"), ("test-model", "wave")}
    first = next(e for e in entries if e["key"]["instruction"] == "wave")
    assert first["codes"] == [HOSTILE] and first["answers"] == [fenced(HOSTILE)]


def test_cache_refuses_a_file_that_is_not_its_entry(tmp_path):
    cache = RewardCodeCache(tmp_path)
    key = CacheKey("raise both arms", "humanoid15", "m", prompt_hash([{"role": "user", "content": "x"}]), 1, 0.7)
    assert cache.get(key) is None
    cache.put(key, [GOOD], [fenced(GOOD)])
    assert cache.get(key) == [GOOD]
    cache.path(key).write_text("{not json")
    with pytest.raises(ValueError, match=re.escape(str(cache.path(key)))):
        cache.get(key)
    cache.path(key).write_text(json.dumps({"version": 1, "key": {"instruction": "other"}, "codes": [GOOD]}))
    with pytest.raises(ValueError, match="field 'key'/'codes'"):
        cache.get(key)


def test_config_from_the_environment(monkeypatch):
    for name in ("GROVE_LLM_MODEL", "OPENAI_BASE_URL", "OPENAI_API_KEY"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ValueError, match="GROVE_LLM_MODEL"):
        LLMConfig.from_env()
    monkeypatch.setenv("GROVE_LLM_MODEL", "qwen2.5-coder")
    with pytest.raises(ValueError, match="OPENAI_API_KEY"):
        LLMConfig.from_env()
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:11434/v1")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-secret")
    config = LLMConfig.from_env(temperature=0.2, samples=None)
    assert (config.model, config.base_url, config.api_key) == ("qwen2.5-coder", "http://127.0.0.1:11434/v1",
                                                              "sk-secret")
    assert config.temperature == 0.2 and config.samples == 1 and "sk-secret" not in repr(config)
    assert LLMConfig.from_env(model="gpt-4o").model == "gpt-4o"
    for bad in (dict(temperature=3.0), dict(samples=0), dict(timeout_s=0), dict(max_attempts=0)):
        with pytest.raises(ValueError, match=f"LLM config {next(iter(bad))}"):
            LLMConfig.from_env(**bad)


# ---- one deadline per request, the cache and corrections (issue 23) -----------------------------------

def test_a_slow_trickle_is_cut_at_the_total_deadline_and_retried():
    """Headers at once, then one byte every 0.1 s: each read is quick, the request is not."""
    with scripted_server([Reply(content=fenced(GOOD), trickle_s=0.1), fenced(GOOD)]) as server:
        llm = writer(server, timeout_s=1.0)
        start = time.monotonic()
        assert llm.generate("raise both arms", "humanoid15") == GOOD
        elapsed = time.monotonic() - start
    assert len(server.requests) == 2 and 1.0 <= elapsed < 2.0
    assert llm.last_retries == ["timed out after 1 s (the whole request)"]
    with scripted_server([Reply(content=fenced(GOOD), trickle_s=0.1)] * 2) as server:
        start = time.monotonic()
        with pytest.raises(LLMError, match=r"attempt 1: timed out after 0.5 s \(the whole request\); attempt 2"):
            writer(server, timeout_s=0.5, max_attempts=2).generate("raise both arms", "humanoid15")
        assert time.monotonic() - start < 1.6


def test_a_correction_never_gets_the_code_it_corrects_from_the_cache(tmp_path):
    fixed = GOOD.replace("0.2", "0.3")
    with scripted_server([fenced(BROKEN), fenced(BROKEN), fenced(fixed)]) as server:
        llm = writer(server, tmp_path)
        first = llm.generate("raise both arms", "humanoid15", "it returns a scalar", BROKEN)
        assert first == BROKEN and len(server.requests) == 1  # the LLM gave the same code again
        assert llm.generate("raise both arms", "humanoid15", "it returns a scalar", BROKEN) == BROKEN
        assert len(server.requests) == 2  # the cached answer is the code corrected: asked anew
        assert llm.generate("raise both arms", "humanoid15", "it returns a scalar", BROKEN) == fixed
        assert llm.generate("raise both arms", "humanoid15", "it returns a scalar", BROKEN) == fixed
        assert len(server.requests) == 3  # a cached answer that differs is a hit
