"""Training-only rewordings: same meaning, other words, and never the held-out phrasings."""
import re
from pathlib import Path

import numpy as np

from sport_train import paraphrase as P
from sport_train.data import load_dataset
from sport_train.dataset import PlacementData

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "scenes" / "dataset-sample"
GRAMMAR = (ROOT / "src" / "datagen" / "grammar.rs").read_text()


def rust_list(name):
    body = re.search(r"const " + name + r": &\[&str\] = &\[(.*?)\];", GRAMMAR, re.DOTALL).group(1)
    return re.findall(r'"([^"]*)"', body)


def held_out_words():
    """Every held-out phrase of the generator, as it may appear inside a sentence."""
    words = [p for ps in P.generator_relation_phrases("HeldOut").values() for p in ps]
    words += rust_list("HELD_OUT_VERBS") + rust_list("HELD_OUT_SYNONYMS")
    # The held-out templates' fixed words ("i would like you to", "should end up", "go ahead and").
    words += [w.strip(" ,") for t in rust_list("HELD_OUT_TEMPLATES") for w in re.split(r"\{\w\}", t) if w.strip(" ,")]
    # The held-out anchor words ("next to", "closest to") of grammar.rs's descriptions.
    anchors = re.search(r"&\[\"near\", \"beside\"\]\s*\} else \{\s*&\[(.*?)\]", GRAMMAR, re.DOTALL).group(1)
    words += re.findall(r'"([^"]*)"', anchors)
    assert len(words) > 15, words  # the parse of grammar.rs found them
    return words


def contains(sentence, phrase):
    return P.phrase_pattern(phrase).search(sentence) is not None


def test_the_training_lists_are_the_generators():
    assert P.TRAIN_RELATION_PHRASES == P.generator_relation_phrases("Train")
    assert P.TRAIN_VERBS == rust_list("TRAIN_VERBS")


def test_no_rewording_word_is_a_held_out_phrasing():
    held = held_out_words()
    ours = [p for ps in P.EXTRA_RELATION_PHRASES.values() for p in ps] + P.EXTRA_VERBS + P.FRAMES
    for phrase in ours:
        for h in held:
            assert not contains(phrase, h), (phrase, h)


def test_rewordings_keep_the_objects_and_the_relation_and_are_deterministic():
    _, instances = load_dataset(SAMPLE)
    sentences = [i["instruction"] for i in instances]
    relations = [i["relation"] for i in instances]
    first = P.paraphrases(sentences, relations, 4, seed=3)
    assert first == P.paraphrases(sentences, relations, 4, seed=3)
    assert first != P.paraphrases(sentences, relations, 4, seed=4)
    held = held_out_words()
    changed = 0
    for s, r, alternatives in zip(sentences, relations, first):
        span = P.find_relation(s, r)
        assert span is not None, (s, r)
        # What follows the relation phrase names the reference(s): kept word for word.
        references = s[span[1]:].strip().rstrip(".?!").split(",")[0].lower()
        # What precedes it, from the movable's description on, too.
        movable = P._VERB.split(s[: span[0]], maxsplit=1)[-1].split()[-1].lower()
        for a in alternatives:
            assert references in a.lower(), (s, a)
            assert movable in a.lower(), (s, a)
            assert P.find_relation(a, r) is not None or any(contains(a, x) for x in P.EXTRA_RELATION_PHRASES[r])
            assert not any(contains(a, h) for h in held), (s, a)
            changed += a.lower() != s.lower()
    assert changed > 0.8 * sum(len(a) for a in first)


def test_on_is_the_on_top_of_phrase_only_when_no_longer_one_fits():
    s = "Put the red mug on top of the box"
    assert s[slice(*P.find_relation(s, "on_top_of"))] == "on top of"
    s = "Put the mug near the plate on to the box"
    assert s[slice(*P.find_relation(s, "on_top_of"))] == "on to"


def test_training_batches_draw_among_the_wordings_and_validation_reads_the_instruction(tmp_path):
    plain = PlacementData(SAMPLE, points=16, progress=False)
    data = PlacementData(SAMPLE, points=16, progress=False, paraphrases=3)
    assert data.text_choices.shape == (data.n, 4)
    assert np.array_equal(data.text_index, data.text_choices[:, 0])
    idx = np.arange(min(8, data.n))
    assert np.allclose(data.batch(idx)["text_hidden"].numpy(), plain.batch(idx)["text_hidden"].numpy(), atol=1e-2)
    rng = np.random.default_rng(0)
    drawn = {tuple(data.batch(idx, rng=rng)["text_hidden"].sum(dim=(1, 2)).tolist()) for _ in range(5)}
    assert len(drawn) > 1
