"""Sentences for the demo corpus: a small grammar of a few hundred words, dense in the words that trigger gestures.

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
    "with for as than then just kind him her were had".split()
)

# A conversational vocabulary of a few hundred words, so that a model sees many words and has to learn
# gestures from what words mean (exporter.synth.gestures.habit), not from a short list of words.
_NOUNS = """
house car dinner music movie weekend garden city river coffee computer problem story idea friend teacher
family morning game book window mountain office party question kitchen school street phone letter picture
money job holiday summer winter evening night week year day hour minute road bridge train station airport
hotel restaurant shop market park beach island forest lake village country world language song band
concert film show television radio newspaper magazine article paper report plan project meeting team
company business customer doctor nurse hospital medicine cold headache dog cat horse bird fish tree flower
grass rain snow wind weather sun sky light colour sound voice noise smell taste bread cheese soup cake
apple sandwich tea beer wine bottle glass cup table chair bed door wall floor room roof box bag key
ticket card gift present birthday wedding baby child brother sister mother father uncle neighbour boss
student class lesson exam answer reason difference chance mistake decision choice change result price
number bit lot piece part side end middle top bottom corner edge point way thing
"""
_ADJECTIVES = """
good strange funny quiet lovely terrible simple different amazing boring new old young small long short
hot warm cold cool wet dry heavy light dark bright loud soft hard easy difficult cheap expensive rich poor
happy sad angry tired busy lucky careful nice great awful weird normal original real important serious
perfect wrong right clear open empty full fresh clean dirty beautiful ugly fast slow early late
"""
_VERBS = (
    ("like", "liked"), ("remember", "remembered"), ("love", "loved"), ("need", "needed"), ("find", "found"),
    ("see", "saw"), ("make", "made"), ("watch", "watched"), ("know", "knew"), ("build", "built"),
    ("buy", "bought"), ("sell", "sold"), ("bring", "brought"), ("take", "took"), ("give", "gave"),
    ("keep", "kept"), ("lose", "lost"), ("break", "broke"), ("fix", "fixed"), ("open", "opened"),
    ("close", "closed"), ("carry", "carried"), ("push", "pushed"), ("pull", "pulled"), ("throw", "threw"),
    ("catch", "caught"), ("cook", "cooked"), ("eat", "ate"), ("drink", "drank"), ("read", "read"),
    ("write", "wrote"), ("hear", "heard"), ("say", "said"), ("tell", "told"), ("ask", "asked"),
    ("answer", "answered"), ("call", "called"), ("visit", "visited"), ("meet", "met"), ("help", "helped"),
    ("try", "tried"), ("start", "started"), ("finish", "finished"), ("change", "changed"), ("move", "moved"),
    ("paint", "painted"), ("play", "played"), ("sing", "sang"), ("draw", "drew"), ("forget", "forgot"),
    ("choose", "chose"), ("hate", "hated"), ("miss", "missed"), ("want", "wanted"), ("learn", "learned"),
)
_ADVERBS = """
really probably actually maybe always sometimes quite pretty totally almost nearly suddenly finally
honestly basically slowly quickly
"""
_PLACES = "home work school London Paris town church".split()
_WORDS = {"{N}": _NOUNS.split(), "{A}": _ADJECTIVES.split(), "{V}": [v for v, _ in _VERBS],
          "{P}": [p for _, p in _VERBS], "{R}": _ADVERBS.split(), "{L}": _PLACES}
# Every word the grammar can say, for exporter.synth.gestures (whose axes of meaning are fitted to it).
VOCABULARY: tuple[str, ...] = tuple(sorted({w.lower() for words in _WORDS.values() for w in words}))

# Templates: {N} noun, {A} adjective, {V} verb, {P} past verb, {R} adverb, {L} place. Commas mark phrase breaks.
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
    "so the {N} was {R} {A}",
    "we {R} {P} the {N} and the {N}",
    "the {A} {N} is {R} {A}",
    "I {R} {V} a {A} {N}",
    "and the {N}, it was {R} {A}",
    "they {P} a {N} for the {N}",
    "so I {P} the {N} for him",
    "the {N} and the {N} were {A}",
    "she {P} the {A} {N} at {L}",
    "we had a {A} {N} at the {N}",
)


@dataclass(frozen=True)
class PlannedWord:
    """One word to speak: its text, whether it carries stress, and the pause after it (s)."""

    text: str
    stressed: bool
    pause_after: float
    filler: bool = False


def _fill(template: str, rng: np.random.Generator) -> str:
    out = []
    for token in template.split(" "):
        bare = token.rstrip(",")
        if bare in _WORDS:
            token = str(rng.choice(_WORDS[bare])) + token[len(bare):]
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
