"""The frozen-state readout of `wording_probe`: it reads a relation that one token carries, and it
cannot read one that no token carries."""
import torch

from sport_train.paraphrase import generator_relation_phrases
from sport_train.wording_probe import fit_readout, pooled


def sentences(n, informative, seed):
    """n sentences of 6 random tokens; with `informative` one token at a random place is its
    class's direction (as a relation word would be), else the tokens say nothing of the class."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 6, 16, generator=g)
    y = torch.randint(0, 3, (n,), generator=g)
    if informative:
        where = torch.randint(0, 6, (n,), generator=g)
        x[torch.arange(n), where] += 4.0 * torch.nn.functional.one_hot(y, 16).float()
    return x, torch.ones(n, 6), y


def test_the_token_readout_finds_the_one_word_that_carries_the_class():
    x, m, y = sentences(300, True, 0)
    predict = fit_readout(x, m, y.tolist(), 3)
    xt, mt, yt = sentences(300, True, 1)
    assert (predict(xt, mt) == yt).float().mean() > 0.9


def test_the_token_readout_is_at_chance_where_no_word_carries_it():
    x, m, y = sentences(300, False, 0)
    predict = fit_readout(x, m, y.tolist(), 3)
    xt, mt, yt = sentences(300, False, 1)
    assert (predict(xt, mt) == yt).float().mean() < 0.5


def test_padding_never_decides_and_pooling_ignores_it():
    x, m, y = sentences(200, True, 0)
    predict = fit_readout(x, m, y.tolist(), 3)
    padded = torch.cat([x, 100.0 * torch.ones(200, 3, 16)], 1)
    mask = torch.cat([m, torch.zeros(200, 3)], 1)
    assert torch.equal(predict(padded, mask), predict(x, m))
    assert torch.allclose(pooled(padded, mask), pooled(x, m))


def test_the_held_out_phrases_are_read_from_the_generator():
    phrases = generator_relation_phrases("HeldOut")
    assert set(phrases) == {"left_of", "right_of", "in_front_of", "behind", "on_top_of", "between"}
    assert "atop" in phrases["on_top_of"]
