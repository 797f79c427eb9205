"""Sentences for the demo corpus: a small grammar dense in the words that trigger gestures.

Each word carries whether it is stressed (content and trigger words are, most function words are not)
and the pause that follows it, so the speech and the gestures can be planned from one list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FILLERS = ("uh", "um")

# Word → gesture kind (exporter.synth.gestures). Kept here so the grammar and the gestures agree.
TRIGGERS: dict[str, str] = {
    **dict.fromkeys(("i", "me", "my", "myself"), "self"),
    **dict.fromkeys(("you", "your"), "you"),
    **dict.fromkeys(("all", "big", "everything", "huge", "everyone"), "spread"),
    **dict.fromkeys(("no", "not", "never", "nothing"), "shake"),
    **dict.fromkeys(("this", "here"), "point_down"),
    **dict.fromkeys(("that", "there"), "point_away"),
    **dict.fromkeys(("up", "high"), "raise"),
}

_UNSTRESSED = frozenset(
    "a an the of to in on at and but or so if is was are it its we they he she do did be "
    "with for as than then just kind".split()
)

_NOUNS = (
    "house car dinner music movie weekend garden city river coffee computer problem story "
    "idea friend teacher family morning game book window mountain office party question"
).split()
_ADJECTIVES = "good strange funny quiet lovely terrible simple different amazing boring".split()
_VERBS = "like remember love need find see make watch know build".split()
_PAST_VERBS = "liked remembered loved needed found saw made watched built".split()
_PLACES = "home work school London town".split()

# Templates: {N} noun, {A} adjective, {V} verb, {P} past verb, {L} place. Commas mark phrase breaks.
_TEMPLATES = (
    "I think that {N} is {A}",
    "you know, the {N} was {A}",
    "I {P} all of it",
    "no, I never {P} that {N}",
    "this is my {N}",
    "look at this {N} here",
    "everything went up, and up",
    "it was a big {N}, a really big {N}",
    "you can {V} everything here",
    "I do not {V} your {N}",
    "that {N} over there is {A}",
    "we went to {L}, and it was {A}",
    "my {N} is up there",
    "not this one, that one",
    "all of my friends {P} the {N}",
    "you and me, we {P} it all",
    "there was nothing in the {N}",
    "so I {P} a {A} {N} at {L}",
    "never again, no",
    "the {N} was huge, you know",
    "I {V} the {N} and the {N}",
    "it goes up here, and then down there",
    "everyone {P} that {A} {N}",
    "your {N} is not {A}",
    "my {N} and your {N}",
    "and then we {P} the {N}",
    "it is kind of {A}",
    "I {V} it, I really do",
    "put it up high",
    "you {P} this {N}, right",
)


@dataclass(frozen=True)
class PlannedWord:
    """One word to speak: its text, whether it carries stress, and the pause after it (s)."""

    text: str
    stressed: bool
    pause_after: float
    filler: bool = False


def _fill(template: str, rng: np.random.Generator) -> str:
    slots = {"{N}": _NOUNS, "{A}": _ADJECTIVES, "{V}": _VERBS, "{P}": _PAST_VERBS, "{L}": _PLACES}
    out = []
    for token in template.split(" "):
        bare = token.rstrip(",")
        if bare in slots:
            token = str(rng.choice(slots[bare])) + token[len(bare):]
        out.append(token)
    return " ".join(out)


def sentence(rng: np.random.Generator) -> list[PlannedWord]:
    """One sentence as planned words; pauses: short between words, longer at commas and at the end."""
    text = _fill(str(rng.choice(_TEMPLATES)), rng)
    tokens = text.split(" ")
    words: list[PlannedWord] = []
    for k, token in enumerate(tokens):
        bare = token.rstrip(",")
        last = k == len(tokens) - 1
        if token.endswith(","):
            pause = float(rng.uniform(0.2, 0.45))
        elif last:
            # Sentence ends; now and then a long pause, so the arms have time to return to rest.
            pause = float(rng.uniform(1.4, 2.6)) if rng.random() < 0.25 else float(rng.uniform(0.45, 0.9))
        else:
            pause = float(rng.uniform(0.01, 0.07))
        lower = bare.lower()
        stressed = lower in TRIGGERS or lower not in _UNSTRESSED
        words.append(PlannedWord(bare, stressed, pause))
        # Occasional hesitation after a short phrase start.
        if not last and k < 3 and rng.random() < 0.05:
            words[-1] = PlannedWord(bare, stressed, float(rng.uniform(0.12, 0.25)))
            words.append(PlannedWord(str(rng.choice(FILLERS)), False, float(rng.uniform(0.15, 0.35)), filler=True))
    return words


def utterance(rng: np.random.Generator, n_words: int) -> list[PlannedWord]:
    """Sentences until at least ``n_words`` words are planned."""
    words: list[PlannedWord] = []
    while len(words) < n_words:
        words.extend(sentence(rng))
    return words
