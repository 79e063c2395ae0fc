from pathlib import Path

import numpy as np
import pytest

from sport_train.data import MOVABLE, REFERENCE, RELATIONS, ShardFormatError, load_dataset, load_shard
from sport_train.pose import pose9_to_matrix

SAMPLE = Path(__file__).resolve().parents[2] / "scenes" / "dataset-sample"


def test_sample_has_the_documented_layout():
    t, instances = load_dataset(SAMPLE)
    n = len(instances)
    assert t["clouds"].shape == (n, 6, 256, 3) and t["clouds"].dtype == np.float32
    assert t["goal_pose"].shape == (n, 9) and t["initial_pose"].shape == (n, 6, 9)
    for i, meta in enumerate(instances):
        types = t["object_type"][i]
        assert (types == MOVABLE).sum() == 1
        assert (types == REFERENCE).sum() == len(meta["reference_ids"]) == (2 if meta["relation"] == "between" else 1)
        assert RELATIONS[t["relation"][i]] == meta["relation"]
        slot = int(np.argmax(types == MOVABLE))
        assert t["object_id"][i, slot] == meta["movable_id"]
        # Valid rotations: the 9-D goal is a proper rotation (Gram-Schmidt is a no-op on it).
        r = pose9_to_matrix(t["goal_pose"][i])[:3, :3]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-4)
        # Clouds sit on or above the table (z >= 0, a few mm of slack) in real units.
        real = t["clouds"][i][types > 0]
        assert real[..., 2].min() > -0.01 and real[..., 2].max() < 0.5


def test_not_a_shard_is_a_clear_error(tmp_path):
    bad = tmp_path / "shard-00000.safetensors"
    bad.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}      ")
    with pytest.raises(Exception):
        load_shard(bad)
    with pytest.raises(FileNotFoundError):
        load_dataset(tmp_path / "empty")


def test_exact_mcnemar_and_the_paired_ablation_table():
    from sport_train.ablation import mcnemar_exact, table

    assert mcnemar_exact(0, 0) == 1.0
    assert abs(mcnemar_exact(1, 5) - 0.21875) < 1e-12  # 2 * (1 + 6) / 64
    assert mcnemar_exact(0, 20) < 1e-5

    def report(flags):
        rate = lambda k: {"rate": sum(f[k] for f in flags) / len(flags), "ci95_low": 0.0, "ci95_high": 1.0}
        rows = {"pose_accuracy": rate(0), "physical_realism": rate(1), "overall": rate(2)}
        return {"overall": rows, "per_relation": [],
                "results": [{"index": i, "instruction": f"cmd {i}", "pose_accurate": a, "realistic": b, "success": c}
                            for i, (a, b, c) in enumerate(flags)]}

    a = report([(True, True, True)] * 6 + [(False, True, False)] * 4)
    b = report([(True, True, True)] * 2 + [(False, True, False)] * 8)
    text = table([("a", a), ("b", b)], against="b")
    assert "| a | 60.0%" in text and "+4/-0 p=0.12" in text


def test_a_fraction_run_reads_the_full_runs_text_cache(tmp_path):
    """Regression: a `--fraction` run replaced the folder's text cache with one of its own
    instructions, so the next full run encoded all 40,000 again (minutes on 2 cores)."""
    import shutil

    from sport_train.dataset import PlacementData
    from sport_train.text import TextEncoder

    folder = tmp_path / "data"
    shutil.copytree(SAMPLE, folder, ignore=shutil.ignore_patterns("text-cache-*"))
    made = []

    def encoder():
        made.append(1)
        return TextEncoder()

    full = PlacementData(folder, points=16, progress=False, encoder_factory=encoder)
    half = PlacementData(folder, points=16, progress=False, encoder_factory=encoder, fraction=0.5)
    PlacementData(folder, points=16, progress=False, encoder_factory=encoder)
    assert len(made) == 1
    assert half.n < full.n
    idx = np.arange(half.n)
    assert np.array_equal(half.batch(idx)["text_hidden"].numpy(), full.batch(idx)["text_hidden"].numpy())


def test_a_scaled_batch_scales_every_length_and_keeps_the_rest():
    """`--scale-augment`: clouds, positions (the movable's height above its support too) and the
    camera scale with the scene; rotations, types and text do not; a factor of 1 changes nothing."""
    from sport_train.dataset import PlacementData

    data = PlacementData(SAMPLE, points=16, progress=False, frame="canonical", height="above-support")
    idx = np.arange(4)
    plain = data.batch(idx)
    k = np.array([0.9, 1.0, 1.1, 1.15])
    scaled = data.batch(idx, scale=k)
    kk = lambda *tail: np.asarray(k, dtype=np.float32).reshape(-1, *([1] * len(tail)))
    assert np.allclose(scaled["clouds"].numpy(), plain["clouds"].numpy() * kk(1, 1, 1), atol=1e-6)
    assert np.allclose(scaled["poses"].numpy()[..., :3], plain["poses"].numpy()[..., :3] * kk(1, 1), atol=1e-6)
    assert np.array_equal(scaled["poses"].numpy()[..., 3:], plain["poses"].numpy()[..., 3:])
    assert np.allclose(scaled["camera_pose"].numpy()[:, :3], plain["camera_pose"].numpy()[:, :3] * kk(1), atol=1e-6)
    assert np.array_equal(scaled["camera_pose"].numpy()[:, 3:], plain["camera_pose"].numpy()[:, 3:])
    for key in ("object_type", "text_hidden", "text_mask", "relation"):
        assert np.array_equal(scaled[key].numpy(), plain[key].numpy()), key
    assert scaled["poses"].dtype == plain["poses"].dtype and scaled["clouds"].dtype == plain["clouds"].dtype
    one = data.batch(idx, scale=np.ones(4))
    assert np.array_equal(one["poses"].numpy(), plain["poses"].numpy())
