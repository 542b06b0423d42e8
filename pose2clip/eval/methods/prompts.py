"""What the prompt baselines change: the red circle (visual prompt), the robot subject (text
prompt), and VLM-RM's goal-baseline projection. Plain numpy and PIL, no model."""

from __future__ import annotations

import re

import numpy as np

ROBOT_SUBJECT = "a humanoid robot"
#: Subjects replaced by the robot ("a person doing a handstand" -> "a humanoid robot doing a handstand").
HUMAN_SUBJECTS = ("a human figure", "a person", "the person", "a man", "the man", "a woman", "the woman", "a human",
                  "the human", "someone", "somebody", "a figure", "a character", "person", "human")
ARTICLES = ("a", "an", "the")
#: Third-person forms that the plain rules (+s, +es, y -> ies) get wrong.
IRREGULAR_THIRD_PERSON = {"be": "is", "have": "has", "do": "does", "go": "goes", "undo": "undoes"}
#: Pronouns of a human subject or of the addressee, made the robot's.
PRONOUNS = {"your": "its", "their": "its", "his": "its", "her": "its", "you": "it",
            "yourself": "itself", "themselves": "itself", "himself": "itself", "herself": "itself"}

#: A word the third-person rules may inflect (plain lower-case English letters).
ENGLISH_WORD = re.compile(r"[a-z]+")

RED = (255, 0, 0)
CIRCLE_MARGIN_PX = 4.0  # gap between the figure's box corners and the circle's inner edge
CIRCLE_WIDTH_PX = 3


def robot_prompt(text: str) -> str:
    """The text rewritten with a humanoid-robot subject (the "text prompt" baseline).

    Rules, the first that applies (case and surrounding space are normalised, the rest of the
    text is kept as written):

    1. it starts with a human subject (:data:`HUMAN_SUBJECTS`: "a person", "someone", "a man"
       ...): that subject becomes "a humanoid robot" and its pronouns the robot's
       (:data:`PRONOUNS`: "their" -> "its", ...): "a person doing a handstand" -> "a humanoid
       robot doing a handstand", "a person crossing their arms" -> "a humanoid robot crossing
       its arms", "someone is kneeling" -> "a humanoid robot is kneeling";
    2. it already starts with "a humanoid robot": unchanged;
    3. it starts with an article (a noun phrase, "a T-pose"): "a humanoid robot in a T-pose";
    4. its first word ends in "-ing" ("jumping in place"): "a humanoid robot jumping in place";
    5. otherwise it is an instruction in the imperative, as the paper's are ("raise both arms",
       "walk while sipping water"): the subject is put in front and the verb that starts the
       text, and the word right after ", then " or " and then ", is put in the third person
       ("raise" -> "raises", "touch" -> "touches", "carry" -> "carries", "do" -> "does"), and
       the pronouns as in 1 ("your" -> "its"): "a humanoid robot raises both arms", "a
       humanoid robot squats, then jumps", "a humanoid robot touches its toes". A verb after a plain " and " keeps its
       form ("squat and clap" -> "a humanoid robot squats and clap"): without a parser, "and"
       joins nouns as often as verbs ("raise both arms and legs").

    A text that none of rules 1-4 fits and whose would-be verb is not a plain English word
    (letters a-z: "一个人举起双手", "¡salta!") raises a ``ValueError`` rather than be given a
    wrong "-s".
    """
    words = " ".join(text.split())
    lower = words.lower()
    for subject in HUMAN_SUBJECTS:
        if lower == subject or lower.startswith(subject + " "):
            return ROBOT_SUBJECT + _robot_pronouns(words[len(subject):])
    if lower == ROBOT_SUBJECT or lower.startswith(ROBOT_SUBJECT + " "):
        return words
    first = lower.split(" ", 1)[0] if lower else ""
    if first in ARTICLES:
        return f"{ROBOT_SUBJECT} in {words[0].lower()}{words[1:]}"
    if first.endswith("ing") and len(first) > 4:
        return f"{ROBOT_SUBJECT} {words[0].lower()}{words[1:]}"
    clauses = re.split(r"(, then | and then )", words)
    out = []
    for i, clause in enumerate(clauses):
        if i % 2 == 0 and clause:  # a clause, not a separator: its first word is the verb
            verb, _, rest = clause.partition(" ")
            if not ENGLISH_WORD.fullmatch(verb.lower()):
                raise ValueError(f"the robot-subject rewrite: expected an English text (a human subject such as "
                                 f"'a person', an article, an -ing word or a verb in the imperative), found the "
                                 f"word {verb!r} where a verb would stand")
            clause = third_person(verb.lower()) + (" " + rest if rest else "")
        out.append(clause)
    return f"{ROBOT_SUBJECT} {_robot_pronouns(''.join(out))}"


def _robot_pronouns(text: str) -> str:
    """``text`` with each whole-word pronoun of :data:`PRONOUNS` replaced (spaces kept)."""
    return " ".join(PRONOUNS.get(w.lower(), w) for w in text.split(" "))


def third_person(verb: str) -> str:
    """The third-person singular present of an English verb in its base form ("raise" -> "raises")."""
    if verb in IRREGULAR_THIRD_PERSON:
        return IRREGULAR_THIRD_PERSON[verb]
    if verb.endswith(("s", "sh", "ch", "x", "z", "o")):
        return verb + "es"
    if len(verb) > 1 and verb.endswith("y") and verb[-2] not in "aeiou":
        return verb[:-1] + "ies"
    return verb + "s"


def circle_around(box: np.ndarray, margin: float = CIRCLE_MARGIN_PX) -> tuple[float, float, float]:
    """Centre (x, y) and inner radius of the circle around a pixel box ``x0, y0, x1, y1``.

    The circle's centre is the box's; its radius reaches the box's corners plus ``margin``, so
    the whole box (and the figure in it) lies inside the circle's inner edge.
    """
    x0, y0, x1, y1 = (float(v) for v in box)
    return 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * float(np.hypot(x1 - x0, y1 - y0)) + margin


def draw_red_circle(image: np.ndarray, box: np.ndarray, width: int = CIRCLE_WIDTH_PX) -> np.ndarray:
    """A copy of an RGB image (H, W, 3) uint8 with a red ring of ``width`` pixels around the figure's box.

    The "visual prompt" of the GROVE paper's image-prompt baseline (after Shtedritski et al.,
    "What does CLIP know about a red circle?", ICCV 2023): the ring's inner edge is
    :func:`circle_around` the box, so no pixel inside it changes; parts of the ring that fall
    outside the image are cut off.
    """
    from PIL import Image, ImageDraw

    cx, cy, r = circle_around(box)
    canvas = Image.fromarray(np.ascontiguousarray(image))
    ImageDraw.Draw(canvas).ellipse((cx - r - width, cy - r - width, cx + r + width, cy + r + width),
                                   outline=RED, width=width)
    return np.asarray(canvas)


def vlm_rm_reward(images: np.ndarray, goals: np.ndarray, baseline: np.ndarray, alpha: float) -> np.ndarray:
    """VLM-RM's goal-baseline regularised CLIP reward (P, T) of image features against goal text features.

    Rocamonde, Montesinos, Nava, Perez, Lindner, "Vision-Language Models are Zero-Shot Reward
    Models for Reinforcement Learning", ICLR 2024 (arXiv:2310.12921), "goal-baseline
    regularization"; the formula as their code computes it (``CLIPReward`` in
    github.com/AlignmentResearch/vlmrm). With ``x`` the
    unit image feature, ``g`` the unit goal-text feature and ``b`` the unit baseline-text
    feature, ``P = alpha * d d^T / |d|^2 + (1 - alpha) * I`` the partial projection onto the
    line from ``b`` to ``g`` (direction ``d = g - b``), the reward is

        R(x) = 1 - 1/2 * || (x - g) P ||^2,

    i.e. ``1 - 1/2 * |alpha * proj_L(x) + (1 - alpha) * x - g|^2`` with ``proj_L`` the
    projection onto the line through ``b`` and ``g``. ``alpha = 0`` is ``1 - |x - g|^2 / 2``,
    the plain cosine of unit vectors; ``alpha = 1`` keeps only the component of ``x - g`` along
    ``d``. In closed form, with ``v = x - g`` and ``s = v . d / |d|``:
    ``|vP|^2 = (1 - alpha)^2 |v|^2 + (2 alpha - alpha^2) s^2``. A goal equal to the baseline
    (``d = 0``: no line) keeps only the ``(1 - alpha)`` part.

    Args:
        images: (P, D) unit image features.
        goals: (T, D) unit goal-text features.
        baseline: (D,) unit baseline-text feature.
        alpha: how much of the projection, in [0, 1].
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"vlm_rm alpha: expected a number in [0, 1], found {alpha!r}")
    x, g, b = (np.asarray(a, np.float64) for a in (images, goals, baseline))
    d = g - b[None]
    length = np.linalg.norm(d, axis=1)
    u = d / np.maximum(length, 1e-12)[:, None]
    u[length < 1e-12] = 0.0
    gg, xg = (g * g).sum(1), x @ g.T
    v2 = (x * x).sum(1)[:, None] + gg[None] - 2 * xg  # |x - g|^2, (P, T)
    s = x @ u.T - (g * u).sum(1)[None]  # (x - g) . u
    return (1.0 - 0.5 * ((1 - alpha) ** 2 * v2 + (2 * alpha - alpha**2) * s**2)).astype(np.float32)
