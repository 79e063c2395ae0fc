"""The training-only realism loss on x0 (`model.physics_terms`): zero at the generator's valid
goals, positive where a pose sinks into the table or another object, or floats."""
import shutil
from pathlib import Path

import numpy as np
import torch

from sport_train.dataset import PlacementData
from sport_train.model import MOVABLE, REFERENCE, physics_terms

SAMPLE = Path(__file__).resolve().parents[2] / "scenes" / "dataset-sample"


def batch(tmp_path):
    # A copy: the fake text states must not become the sample's cache.
    shutil.copy(SAMPLE / "shard-00000.safetensors", tmp_path)
    d = PlacementData(tmp_path, points=128, frame="canonical", progress=False, encoder_factory=_NoText)
    return d, d.batch(np.arange(d.n))


class _NoText:
    """The text states are irrelevant here: zeros of the cache's shape."""

    def encode(self, sentences):
        return np.zeros((len(sentences), 4, 384), dtype=np.float16), np.ones((len(sentences), 4), dtype=np.float32)


def test_valid_goals_cost_nothing(tmp_path):
    _, b = batch(tmp_path)
    pen, sup = physics_terms(b["poses"], b["clouds"], b["object_type"])
    assert float(pen.max()) < 1e-4 and float(sup.max()) < 1e-4


def test_sinking_into_the_reference_or_floating_costs(tmp_path):
    d, b = batch(tmp_path)
    types = b["object_type"]
    on_top = torch.tensor([i["relation"] == "on_top_of" for i in d.instances])
    poses = b["poses"].clone()
    mov = types == MOVABLE
    # Sunk 3 cm: into the table, or into the reference for "on top of".
    sunk = poses.clone()
    sunk[mov, 2] -= 0.03
    pen, _ = physics_terms(sunk, b["clouds"], types)
    assert bool((pen > 1e-3).all()), pen
    # Moved onto the reference's centre at the goal's height minus 2 cm: inside it.
    inside = poses.clone()
    ref_slot = (types == REFERENCE).float().argmax(1)
    ar = torch.arange(len(types))
    inside[ar, mov.float().argmax(1), :2] = poses[ar, ref_slot, :2]
    inside[mov, 2] -= 0.02
    pen, _ = physics_terms(inside, b["clouds"], types)
    assert bool((pen[on_top] > 5e-4).all()), pen
    # Floating 5 cm above the support.
    up = poses.clone()
    up[mov, 2] += 0.05
    _, sup = physics_terms(up, b["clouds"], types)
    # (Generous on purpose: beside a taller object, within the 2 cm margin of its seen
    # footprint, a floating pose may count as supported by it.)
    assert int((sup > 0.02).sum()) >= len(sup) - 2, sup
    # Differentiable: the gradient pushes a sunk pose up.
    x = sunk.clone().requires_grad_(True)
    pen, sup = physics_terms(x, b["clouds"], types)
    (pen + sup).sum().backward()
    assert bool((x.grad[mov][:, 2] < 0).all()), x.grad[mov][:, 2]


def test_with_a_height_above_the_support_the_loss_reads_only_goals_on_the_table(tmp_path):
    """`--physics-loss` with `--height above-support`: the predicted z is absolute only where the
    goal rests on the table, so "on top of" instances add nothing to the realism loss."""
    from sport_train.data import RELATIONS
    from sport_train.model import ON_TOP_OF, ModelConfig, SportModel, diffusion_loss

    _, b = batch(tmp_path)
    torch.manual_seed(0)
    m = SportModel(ModelConfig(d_model=32, shape_dim=16, heads=2, layers=1, ff=64, steps=20, prediction="x0"))

    def physics_m(relation):
        parts = {}
        g = torch.Generator().manual_seed(1)
        diffusion_loss(m, dict(b, relation=torch.full_like(b["relation"], relation)), 2, generator=g,
                       parts=parts, physics_weight=1.0, physics_max_t=20, physics_on_table_only=True)
        return parts["physics_m"]

    assert physics_m(ON_TOP_OF) == 0.0
    assert physics_m(RELATIONS.index("left_of")) > 0.0
