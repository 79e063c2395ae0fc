"""`collapse.summary`: it names a collapsed encoder (every token one vector, two relations one
state) and does not call a healthy one collapsed."""
import numpy as np

from sport_train.collapse import summary


def test_identical_tokens_and_a_shared_state_between_two_relations_are_reported():
    code = {"left_of": [1.0, 0.0, 0.0], "behind": [1.0, 0.0, 0.0], "right_of": [0.0, 1.0, 0.0]}
    relations = ["left_of", "behind", "right_of"] * 4
    per_sentence = [np.tile(code[r], (5, 1)) for r in relations]
    least, distinct, pairs = summary(per_sentence, relations)
    assert least > 0.999
    assert distinct == 2
    assert pairs[("left_of", "behind")] > 0.999
    assert abs(pairs[("left_of", "right_of")]) < 1e-6


def test_random_tokens_are_neither_alike_nor_collapsed():
    rng = np.random.default_rng(0)
    relations = ["left_of", "right_of"] * 10
    per_sentence = [rng.standard_normal((6, 32)) for _ in relations]
    least, distinct, pairs = summary(per_sentence, relations)
    assert least < 0.5
    assert distinct == len(relations)
    assert abs(pairs[("left_of", "right_of")]) < 0.5
