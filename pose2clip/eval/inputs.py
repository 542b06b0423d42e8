"""Every input of ``pose2clip eval`` read and checked before any method runs.

The report folder, the POSES, TEXTS and RATINGS files, the ground truth the score needs (a
mean rating that differs between poses on every text), the texts the robot-subject rewrite
must understand (``text_prompt``, ``vlm_rm``) and the texts' length in the CLIP's tokens: each
problem is one error naming the file, the row (or line) and the field, raised in seconds
rather than after the methods' minutes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pose2clip.eval.evalset import EvalPoses, EvalTexts, load_eval_poses, load_texts
from pose2clip.eval.ratings import Ratings, check_ground_truth_varies, read_ratings
from pose2clip.formats.errors import PoseDataError


@dataclass(frozen=True)
class EvalInputs:
    """The checked inputs of one evaluation run."""

    poses: EvalPoses
    texts: EvalTexts
    ratings: Ratings


def check_out_dir(out: str | os.PathLike, overwrite: bool, report_files: Sequence[str]) -> None:
    """Refuse an OUT that is a file, lies under a file or an unwritable folder, or holds an earlier report.

    An earlier report (any of ``report_files`` in OUT) is refused unless ``overwrite``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"-o {out}: expected a folder for the report, found an existing file")
    ancestor = out
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise NotADirectoryError(f"-o {out}: expected a folder for the report, found {ancestor}, a file, on its path")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ValueError(f"-o {out}: expected a folder this user can write, found {ancestor} not writable")
    earlier = [n for n in report_files if (out / n).exists()]
    if earlier and not overwrite:
        raise FileExistsError(f"{out}: holds an earlier report ({', '.join(earlier)}); "
                              "choose another output folder or pass --overwrite to replace it")


def _text_place(texts: EvalTexts, i: int) -> str:
    return f"on line {texts.lines[i]}" if texts.lines else f"(text {i})"


def check_robot_texts(texts: EvalTexts) -> list[str]:
    """Every text rewritten with the humanoid-robot subject (``robot_prompt``), or a ``PoseDataError``
    naming the texts file, the line and the field ``text`` for one the rewrite does not understand."""
    from pose2clip.eval.methods.prompts import robot_prompt

    rewritten = []
    for i, text in enumerate(texts.texts):
        try:
            rewritten.append(robot_prompt(text))
        except ValueError as error:
            raise PoseDataError(str(texts.path), "text", "a text the robot-subject rewrite of text_prompt and vlm_rm "
                                "understands (leave those methods out, or pass --no-vlm-rm-robot-goal and leave "
                                "out text_prompt)", f"{text!r} {_text_place(texts, i)}: {error}") from None
    return rewritten


def clip_tokenizer(model: str):
    """The open_clip tokenizer of a CLIP model name or model-config JSON (no weights are loaded)."""
    from pose2clip.clip.factory import tokenizer_of

    return tokenizer_of(model)


def clip_token_count(tokenizer, text: str) -> int | None:
    """How many tokens CLIP reads for ``text``, start and end tokens included (None: a tokenizer
    that does not say; open_clip's BPE ``SimpleTokenizer`` does)."""
    encode = getattr(tokenizer, "encode", None)
    return None if encode is None else len(encode(text)) + 2


def check_token_lengths(texts: EvalTexts, tokenizer, rewritten: Sequence[str] | None = None) -> None:
    """Refuse a text (or its robot-subject rewrite) longer than the CLIP's context, which CLIP would cut silently."""
    limit = getattr(tokenizer, "context_length", None)
    if not limit:
        return
    for i, text in enumerate(texts.texts):
        for what, shown in (("the text", text), ("its robot-subject rewrite", rewritten[i] if rewritten else None)):
            count = None if shown is None else clip_token_count(tokenizer, shown)
            if count is not None and count > limit:
                raise PoseDataError(str(texts.path), "text", f"a text within CLIP's {limit} tokens (start and end "
                                    "included; a longer one would be cut)",
                                    f"{count} tokens in {what} {_text_place(texts, i)} ({shown[:60]!r}...)")


def load_eval_inputs(poses: str | os.PathLike, texts: str | os.PathLike, ratings: str | os.PathLike, *,
                     out: str | os.PathLike, overwrite: bool, report_files: Sequence[str],
                     robot_rewrite: bool = False, clip_model: str | None = None,
                     extra_texts: Sequence[tuple[str, str]] = ()) -> EvalInputs:
    """Read and check every input of an evaluation run, OUT first, then POSES, TEXTS, RATINGS.

    ``robot_rewrite``: the methods include the robot-subject rewrite (``text_prompt``, or
    ``vlm_rm`` with its robot goal); ``clip_model``: the run's CLIP, whose tokenizer counts the
    texts' tokens; ``extra_texts``: (flag, text) pairs the CLIP also reads (VLM-RM's baseline).
    """
    check_out_dir(out, overwrite, report_files)
    eval_poses, eval_texts = load_eval_poses(poses), load_texts(texts)
    eval_ratings = read_ratings(ratings, eval_poses.ids, eval_texts.ids)
    check_ground_truth_varies(eval_ratings)
    rewritten = check_robot_texts(eval_texts) if robot_rewrite else None
    if clip_model is not None:
        tokenizer = clip_tokenizer(clip_model)
        check_token_lengths(eval_texts, tokenizer, rewritten)
        limit = getattr(tokenizer, "context_length", None)
        for flag, text in extra_texts:
            count = clip_token_count(tokenizer, text)
            if limit and count is not None and count > limit:
                raise ValueError(f"{flag}: expected a text within CLIP's {limit} tokens, found {count} tokens")
    return EvalInputs(eval_poses, eval_texts, eval_ratings)
