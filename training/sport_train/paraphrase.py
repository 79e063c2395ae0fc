"""More wordings of a training instruction, for training only (`train.py --paraphrases K`).

The generator (`src/datagen/grammar.rs`) is the source of an instruction's meaning; this module
only rewords a sentence it made, keeping the objects' descriptions as they are: it swaps the
relation phrase for another one of the same relation, the verb for another verb, and wraps the
command in another politeness frame, from lists wider than the generator's training lists.
The generator's held-out phrasings (relation phrases, verbs, templates, synonyms) stay out of
these lists (`tests/test_paraphrase.py` reads them from the Rust source), so the held-out
evaluation still measures wording the model never saw; the test set's own instructions are
unchanged (they come from the generator, which this module does not touch).

Why: read as written, held-out phrasings cost the committed model 12 points and "atop"/"upon"
most of "on top of" (model card, "Limits"): its text path knows the handful of phrasings it was
trained on, not the relation they share.
"""
import re
from pathlib import Path

import numpy as np

# The generator's training phrases (grammar.rs, `relation_phrases(_, Train)`): what to find.
TRAIN_RELATION_PHRASES = {
    "left_of": ["to the left of", "left of", "on the left side of", "on the left of", "at the left of"],
    "right_of": ["to the right of", "right of", "on the right side of", "on the right of", "at the right of"],
    "in_front_of": ["in front of", "to the front of", "before"],
    "behind": ["behind", "in back of"],
    "on_top_of": ["on top of", "onto", "on", "on to"],
    "between": ["between"],
}
TRAIN_VERBS = ["put", "place", "move", "set", "position", "bring", "drop", "lay", "stand"]

_GRAMMAR = Path(__file__).resolve().parents[2] / "src" / "datagen" / "grammar.rs"
_RUST_RELATIONS = {"LeftOf": "left_of", "RightOf": "right_of", "InFrontOf": "in_front_of", "Behind": "behind",
                   "OnTopOf": "on_top_of", "Between": "between"}


def generator_relation_phrases(phrasing):
    """The generator's relation phrases for `phrasing` ("Train" or "HeldOut"), per relation, read
    from `grammar.rs` itself (the source of truth the lists above must follow)."""
    grammar = _GRAMMAR.read_text()
    found = {}
    for rel, body in re.findall(r"\((\w+), " + phrasing + r"\) => &\[(.*?)\]", grammar, re.DOTALL):
        found[_RUST_RELATIONS[rel]] = re.findall(r'"([^"]*)"', body)
    return found


# What a rewording may use instead: the generator's own phrases and these.
EXTRA_RELATION_PHRASES = {
    "left_of": ["just left of", "slightly to the left of", "off to the left of", "leftward of",
                "left of and near", "to the left and close to"],
    "right_of": ["just right of", "slightly to the right of", "off to the right of", "rightward of",
                 "right of and near", "to the right and close to"],
    "in_front_of": ["just in front of", "ahead of", "on the near side of", "nearer to me than",
                    "in the front of", "closer to the camera than"],
    "behind": ["just behind", "on the far side of", "beyond", "farther away than", "further back than",
               "in the back of"],
    "on_top_of": ["on the top of", "up on", "resting on", "sitting on", "stacked on", "on the surface of",
                  "up onto", "on the upper side of"],
    "between": ["midway between", "halfway between", "in the gap between", "centred between",
                "in the middle of", "right between"],
}
EXTRA_VERBS = ["get", "leave", "carry", "rest", "pop", "slide", "stick", "arrange", "settle"]
# Frames around the command, `{c}` the bare command (the generator's own frame taken off first).
FRAMES = ["{c}", "{c}", "please {c}", "could you {c}?", "{c}, please", "{c}, thanks", "now {c}",
          "hey, {c}", "{c} for me", "i need you to {c}", "could you please {c}", "{c}, if you can",
          "{c} now", "your task: {c}", "{c}, ok?", "try to {c}", "can you {c} for me?"]
# The generator's frames (grammar.rs TRAIN_TEMPLATES and POLITE), to take off.
_PREFIXES = ["please", "could you", "can you", "would you", "kindly", "now"]
_SUFFIXES = [", please", ", thanks"]


def bare(sentence):
    """The command without the generator's politeness frame, lower case, no final stop."""
    s = sentence.strip().rstrip(".?!").strip()
    s = s[:1].lower() + s[1:]
    for suffix in _SUFFIXES:
        if s.endswith(suffix):
            s = s[: -len(suffix)]
    for prefix in _PREFIXES:
        if s.startswith(prefix + " "):
            s = s[len(prefix) + 1:]
            break
    return s


def phrase_pattern(phrase):
    """A phrase as a whole-word, case-blind pattern ("on" is not found in "onto" or "on-line")."""
    return re.compile(r"(?<![\w-])" + re.escape(phrase) + r"(?![\w-])", re.IGNORECASE)


# Longest first, so "on top of" is found before "on".
_FIND = {r: sorted(ps, key=len, reverse=True) for r, ps in TRAIN_RELATION_PHRASES.items()}
_VERB = re.compile(r"(?<![\w-])(" + "|".join(TRAIN_VERBS) + r")(?![\w-])", re.IGNORECASE)


def find_relation(sentence, relation):
    """(start, end) of the relation phrase in a generated sentence, or None: the first match of
    the relation's longest training phrase after the verb. Object descriptions never hold a
    relation phrase of their own instruction's relation, except the anchors "near"/"beside",
    which are not relation phrases."""
    verb = _VERB.search(sentence)
    after = verb.end() if verb else 0
    best = None
    for phrase in _FIND[relation]:
        m = phrase_pattern(phrase).search(sentence, after)
        if m and (best is None or m.start() < best[0] or (m.start() == best[0] and m.end() > best[1])):
            best = (m.start(), m.end())
    return best


def reword(sentence, relation, rng):
    """One rewording of `sentence` (a generator instruction for `relation`), lower case like the
    parse reads it; the sentence itself when its relation phrase is not found."""
    span = find_relation(sentence, relation)
    if span is None:
        return sentence
    phrases = TRAIN_RELATION_PHRASES[relation] + EXTRA_RELATION_PHRASES[relation]
    s = sentence[: span[0]] + phrases[rng.integers(len(phrases))] + sentence[span[1]:]
    verb = _VERB.search(s)
    if verb and rng.random() < 0.5:
        verbs = TRAIN_VERBS + EXTRA_VERBS
        s = s[: verb.start()] + verbs[rng.integers(len(verbs))] + s[verb.end():]
    s = bare(s)
    frame = FRAMES[rng.integers(len(FRAMES))]
    return frame.replace("{c}", s)


def paraphrases(sentences, relations, count, seed=0):
    """`count` rewordings of each sentence, deterministic in `seed` and each sentence's index:
    a list (one per sentence) of lists of strings."""
    out = []
    for i, (s, r) in enumerate(zip(sentences, relations)):
        rng = np.random.default_rng([seed, i])
        out.append([reword(s, r, rng) for _ in range(count)])
    return out
