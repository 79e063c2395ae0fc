"""The SPORT model: shapes, what is noised, the sampler, the Gram-Schmidt pose, export parity."""
from pathlib import Path
import json

import numpy as np
import pytest
import torch

from sport_train import model as M
from sport_train.dataset import PlacementData, object_frame_clouds, split_indices
from sport_train.export import check_parity, example_inputs, export, ENCODER_INPUTS
from sport_train.pose import gram_schmidt
from sport_train.train import main as train_main

SAMPLE = Path(__file__).resolve().parents[2] / "scenes" / "dataset-sample"


def small_model(seed=0, point_encoder="pointnet", **options):
    torch.manual_seed(seed)
    return M.SportModel(M.ModelConfig(d_model=32, shape_dim=16, heads=2, layers=2, ff=64, steps=20,
                                      point_encoder=point_encoder, **options)).eval()


ENCODERS = pytest.mark.parametrize("point_encoder", ["pointnet", "pct"])


@ENCODERS
def test_shapes_at_several_batch_object_and_text_sizes(point_encoder):
    m = small_model(point_encoder=point_encoder)
    for b, length, o, p in [(1, 3, 1, 8), (4, 9, 6, 32)]:
        ex = example_inputs(m.cfg, b, length, o, p)
        context, cmask, shape = m.encoder(*[ex[k] for k in ENCODER_INPUTS])
        assert context.shape == (b, length + 1, 32) and cmask.shape == (b, length + 1)
        assert shape.shape == (b, o, 16)
        eps = m.denoiser(context, cmask, shape, ex["object_type"], ex["poses"], ex["t"])
        assert eps.shape == (b, o, M.POSE_DIM)


@ENCODERS
def test_packed_encoder_equals_padded_encoder(point_encoder):
    m = small_model(point_encoder=point_encoder)
    ex = example_inputs(m.cfg, 3, 5, 4, 16)
    a = m.encoder(*[ex[k] for k in ENCODER_INPUTS])
    b = m.encoder.encode_packed(*[ex[k] for k in ENCODER_INPUTS])
    for x, y in zip(a, b):
        assert torch.allclose(x, y, atol=1e-6)


@ENCODERS
def test_point_encoders_ignore_the_order_of_points(point_encoder):
    m = small_model(point_encoder=point_encoder)
    clouds = torch.randn(3, 40, 3) * 0.05
    perm = torch.randperm(40)
    a = m.encoder.points(clouds)
    b = m.encoder.points(clouds[:, perm])
    assert a.shape == (3, 16) and torch.allclose(a, b, atol=1e-5)


def test_pct_neighbours_are_the_nearest_points_and_gather_matches_indexing():
    points = torch.randn(2, 30, 3)
    idx = M.knn_indices(points, 5)
    d = torch.cdist(points, points)
    assert torch.equal(idx[..., 0], torch.arange(30).expand(2, 30))  # itself first
    kth = d.sort(dim=-1).values[..., 4]
    assert torch.all(d.gather(-1, idx).amax(-1) <= kth + 1e-6)
    feats = torch.randn(2, 30, 7)
    nb = M.gather_neighbours(feats, idx)
    assert torch.equal(nb[1, 3, 2], feats[1, idx[1, 3, 2]])


def test_config_without_point_encoder_is_a_pointnet_and_unknown_encoders_are_refused():
    d = M.ModelConfig().to_dict()
    del d["point_encoder"]  # checkpoints from before the option
    assert M.ModelConfig.from_dict(d).point_encoder == "pointnet"
    with pytest.raises(ValueError, match="point_encoder"):
        M.ModelConfig(point_encoder="dgcnn")


def test_empty_object_slots_do_not_change_the_prediction():
    m = small_model()
    ex = example_inputs(m.cfg, 1, 4, 3, 16)
    ex["object_type"][0, 2] = M.EMPTY
    ctx, cm, sh = m.encoder(*[ex[k] for k in ENCODER_INPUTS])
    eps = m.denoiser(ctx, cm, sh, ex["object_type"], ex["poses"], ex["t"])
    poses2 = ex["poses"].clone()
    poses2[0, 2] = 5.0  # garbage in the empty slot
    eps2 = m.denoiser(ctx, cm, sh, ex["object_type"], poses2, ex["t"])
    assert torch.allclose(eps[0, :2], eps2[0, :2], atol=1e-5)


def test_only_the_movable_pose_is_noised():
    x0 = torch.randn(2, 4, 9)
    types = torch.tensor([[1, 2, 3, 0], [3, 1, 2, 2]])
    m = small_model()
    xt = M.noise_poses(x0, types == M.MOVABLE, torch.tensor([20, 5]), m.alpha_bars, torch.randn(2, 4, 9))
    moved = (xt - x0).abs().sum(-1) > 0
    assert torch.equal(moved, types == M.MOVABLE)


def test_loss_ignores_predictions_on_fixed_objects():
    """The loss reads only the movable slot: its gradient on every other slot's output is zero."""
    m = small_model()
    ex = example_inputs(m.cfg, 2, 4, 3, 8)
    batch = {k: ex[k] for k in ENCODER_INPUTS}
    batch["poses"] = ex["poses"]
    grads = {}
    def keep_grad(module, inputs, out):
        out.register_hook(lambda g: grads.setdefault("g", g))

    hook = m.denoiser.head.register_forward_hook(keep_grad)
    loss = M.diffusion_loss(m, batch, draws=2, generator=torch.Generator().manual_seed(0))
    loss.backward()
    hook.remove()
    g = grads["g"]
    types = ex["object_type"].repeat_interleave(2, 0)
    assert torch.all(g[types != M.MOVABLE] == 0)
    assert torch.any(g[types == M.MOVABLE] != 0)


def test_sampler_keeps_fixed_poses_and_is_deterministic_in_its_noise():
    m = small_model()
    ex = example_inputs(m.cfg, 2, 4, 3, 8)
    g = torch.Generator().manual_seed(3)
    n0, ns = torch.randn(2, 3, 9, generator=g), torch.randn(m.cfg.steps, 2, 3, 9, generator=g)
    a = M.sample(m, ex, n0, ns)
    b = M.sample(m, ex, n0, ns)
    assert a.shape == (m.cfg.steps + 1, 2, 3, 9)
    assert torch.equal(a, b)
    fixed = ex["object_type"] != M.MOVABLE
    assert torch.allclose(a[:, fixed], ex["poses"][fixed].expand(a.shape[0], -1, -1), atol=1e-6)


def test_gram_schmidt_of_sampled_rotation_vectors_is_a_rotation():
    v = np.random.default_rng(0).normal(size=(50, 6))
    r = gram_schmidt(v[:, :3], v[:, 3:])
    assert np.allclose(np.einsum("nji,njk->nik", r, r), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(r), 1.0)


def test_object_frame_clouds_invert_the_pose():
    rng = np.random.default_rng(1)
    a = rng.normal(size=3)
    b = rng.normal(size=3)
    r = gram_schmidt(a, b)
    pose = np.concatenate([[0.1, -0.2, 0.03], r[:, 0], r[:, 1]]).astype(np.float32)
    local = rng.normal(size=(5, 3)).astype(np.float32) * 0.05
    world = local @ r.T.astype(np.float32) + pose[:3]
    back = object_frame_clouds(world[None, None], pose[None, None])[0, 0]
    assert np.allclose(back, local, atol=1e-5)


def test_split_is_deterministic_and_disjoint():
    a, b = split_indices(100, 0.1, seed=4)
    c, d = split_indices(100, 0.1, seed=4)
    assert np.array_equal(a, c) and np.array_equal(b, d)
    assert len(b) == 10 and not set(a) & set(b)


def test_dataset_batches_from_the_committed_sample():
    data = PlacementData(SAMPLE, points=64, progress=False)
    batch = data.batch(np.arange(4))
    assert batch["clouds"].shape[2] == 64 and batch["clouds"].shape[-1] == 3
    mov = batch["object_type"] == M.MOVABLE
    assert torch.all(mov.sum(1) == 1)
    # Object-frame clouds are centred near the object's origin (objects are < 0.5 m).
    real = batch["object_type"] != M.EMPTY
    assert batch["clouds"][real].abs().max() < 0.5


@ENCODERS
def test_training_resumes_and_export_matches_onnxruntime(tmp_path, point_encoder):
    out = tmp_path / "run"
    args = ["--data", str(SAMPLE), "--out", str(out), "--batch", "4", "--draws", "2", "--d-model", "32",
            "--layers", "1", "--val-fraction", "0.25", "--val-every", "2", "--log-every", "1",
            "--checkpoint-every", "2", "--no-progress", "--points", "32", "--point-encoder", point_encoder]
    assert train_main(args + ["--steps", "2"]) == 2
    assert train_main(args + ["--steps", "3", "--lr", "5e-5"]) == 3  # resumed, one more step
    resumed = torch.load(out / "checkpoint.pt", weights_only=False)
    assert resumed["optimizer"]["param_groups"][0]["lr"] == 5e-5  # --lr applies on resume
    lines = (out / "log.jsonl").read_text().splitlines()
    assert any('"val_loss"' in line for line in lines)
    from sport_train.export import load_checkpoint

    model, ckpt = load_checkpoint(out / "checkpoint.pt")
    assert ckpt["step"] == 3 and model.cfg.point_encoder == point_encoder
    export(model, ckpt, tmp_path / "model", check=False)
    assert check_parity(model, tmp_path / "model") < 2e-4


def test_torch_minilm_matches_the_frozen_onnx_encoder():
    """The trainable-encoder ablation starts from the same weights the int8 graph quantised."""
    from sport_train.bert import MiniLM
    from sport_train.text import TextEncoder

    enc = TextEncoder()
    sentences = ["put the red mug to the left of the bowl", "place the can on top of the plate"]
    ids, mask = enc.tokenize(sentences)
    onnx_hidden, _ = enc.encode(sentences)
    with torch.no_grad():
        ours = MiniLM.pretrained()(torch.from_numpy(ids), torch.from_numpy(mask), torch.zeros_like(torch.from_numpy(ids))).numpy()
    m = mask.astype(bool)
    a, b = ours[m], onnx_hidden[m]
    cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    assert cos.min() > 0.98, cos.min()


def test_torchrun_data_parallel_on_two_cpu_processes(tmp_path):
    """`torchrun --nproc_per_node 2` (gloo on CPU) trains and checkpoints once, from rank 0."""
    import subprocess
    import sys

    torchrun = Path(sys.executable).with_name("torchrun")
    out = tmp_path / "ddp"
    r = subprocess.run(
        [str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "sport_train.train", "--data", str(SAMPLE),
         "--out", str(out), "--steps", "2", "--batch", "4", "--draws", "2", "--d-model", "32", "--layers", "1",
         "--val-fraction", "0.25", "--val-every", "2", "--no-progress", "--threads", "1"],
        cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    import json

    assert json.loads((out / "config.json").read_text())["world_size"] == 2
    assert (out / "checkpoint.pt").exists()


def test_step_benchmark_times_both_point_encoders(capsys):
    from sport_train.bench import main as bench_main

    rows = bench_main(["--data", str(SAMPLE), "--steps", "2", "--batch", "4", "--draws", "2",
                       "--points", "32", "--threads", "1"])
    assert set(rows) == set(M.POINT_ENCODERS) and all(t > 0 for t in rows.values())
    assert "pct / pointnet" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench_main(["--data", str(SAMPLE), "--steps", "1"])


def test_x0_models_convert_their_prediction_to_the_noise():
    torch.manual_seed(0)
    m = M.SportModel(M.ModelConfig(d_model=32, shape_dim=16, heads=2, layers=1, ff=64, steps=20,
                                   prediction="x0")).eval()
    ex = example_inputs(m.cfg, 3, 5, 3, 8)
    context, cmask, shape = m.encoder(*[ex[k] for k in ENCODER_INPUTS])
    x0 = m.denoiser(context, cmask, shape, ex["object_type"], ex["poses"], ex["t"])
    eps = m.predict_eps(context, cmask, shape, ex["object_type"], ex["poses"], ex["t"])
    ab = m.alpha_bars[ex["t"] - 1].float()[:, None, None]
    # x_t = sqrt(ab) x0 + sqrt(1 - ab) eps
    assert torch.allclose(ab.sqrt() * x0 + (1 - ab).sqrt() * eps, ex["poses"], atol=1e-5)


def test_relation_loss_reaches_the_movable_token_and_ema_lags_the_weights(tmp_path):
    from sport_train.train import Ema

    m = small_model()
    data = PlacementData(SAMPLE, points=16, progress=False, frame="canonical")
    batch = data.batch(np.arange(4))
    head = torch.nn.Linear(32, M.RELATION_COUNT)
    parts = {}
    loss = M.diffusion_loss(m, batch, 2, relation_head=head, relation_weight=0.1, parts=parts)
    assert parts["relation"] > 0 and abs(float(loss) - parts["pose"] - 0.1 * parts["relation"]) < 1e-4
    loss.backward()
    assert head.weight.grad.abs().sum() > 0
    ema = Ema(m, 0.9)
    before = {k: v.clone() for k, v in ema.shadow.items()}
    with torch.no_grad():
        for p in m.parameters():
            p.add_(1.0)
    ema.update(m)
    k = "denoiser.head.weight"
    moved = (ema.shadow[k] - before[k]).mean()
    assert 0.0 < moved < 1.0  # part of the way


def test_paper_faithful_recipe_trains_and_exports(tmp_path):
    out = tmp_path / "run"
    args = ["--data", str(SAMPLE), "--out", str(out), "--batch", "4", "--draws", "2", "--d-model", "32",
            "--layers", "1", "--val-fraction", "0.25", "--val-every", "2", "--log-every", "1",
            "--no-progress", "--points", "16", "--paper-faithful", "--steps", "2"]
    assert train_main(args) == 2
    from sport_train.export import load_checkpoint

    model, ckpt = load_checkpoint(out / "checkpoint.pt")
    assert (model.cfg.frame, model.cfg.prediction) == ("world", "eps")
    assert "ema" not in ckpt and "relation_head" not in ckpt
    export(model, ckpt, tmp_path / "model", check=False)
    assert check_parity(model, tmp_path / "model") < 2e-4


def test_bert_train_stage_two_goes_on_from_the_fine_tuned_text_encoder(tmp_path):
    """Regression: `--init-from` loaded the denoiser only, so the second stage of the BERT-train
    ablation (`ablate.sh RECIPE=final`) restarted the text encoder from the pretrained weights."""
    common = ["--data", str(SAMPLE), "--batch", "4", "--draws", "2", "--d-model", "32", "--layers", "1",
              "--val-fraction", "0.25", "--val-every", "100", "--no-progress", "--points", "16",
              "--train-text-encoder", "--threads", "1"]
    assert train_main(common + ["--out", str(tmp_path / "stage1"), "--steps", "2", "--lr", "1e-2"]) == 2
    from sport_train.bert import MiniLM
    from sport_train.export import load_checkpoint

    model, ckpt = load_checkpoint(tmp_path / "stage1" / "checkpoint.pt")
    export(model, ckpt, tmp_path / "stage1" / "model", check=False)
    tuned = torch.load(tmp_path / "stage1" / "model" / "model.pt", weights_only=False)["text_encoder"]
    pretrained = MiniLM.pretrained().state_dict()
    k = next(k for k in tuned if tuned[k].dtype.is_floating_point and not torch.equal(tuned[k], pretrained[k]))
    assert train_main(common + ["--out", str(tmp_path / "stage2"), "--steps", "1", "--lr", "0",
                                "--init-from", str(tmp_path / "stage1" / "model" / "model.pt")]) == 1
    stage2 = torch.load(tmp_path / "stage2" / "checkpoint.pt", weights_only=False)["text_encoder"]
    assert torch.equal(stage2[k], tuned[k])


def test_training_the_top_text_layers_reads_the_lower_layers_from_the_cache_and_keeps_them(tmp_path):
    """`--train-text-layers 2`: the cached states entering layer 4 are what the frozen layers
    give (so the split run computes the same text states as the whole encoder), the lower layers
    and embeddings stay pretrained, the top two learn, and the export ships the whole encoder."""
    from sport_train.bert import LowerStates, MiniLM
    from sport_train.export import load_checkpoint

    m = MiniLM.pretrained().eval()
    lower = LowerStates(4)
    states, mask = lower.encode(["put the red mug on the plate", "place the can left of the bowl please"])
    ids = torch.zeros(mask.shape, dtype=torch.int64)
    for i, e in enumerate(lower.tokenizer.encode_batch(["put the red mug on the plate",
                                                        "place the can left of the bowl please"])):
        ids[i, : len(e.ids)] = torch.tensor(e.ids)
    tmask = torch.from_numpy(mask).to(torch.int64)
    with torch.no_grad():
        whole = m(ids, tmask, torch.zeros_like(ids)) * tmask[..., None]
        split = m.upper(torch.from_numpy(states), torch.from_numpy(mask), 4) * tmask[..., None]
    assert float((whole - split).abs().max()) < 1e-4
    out = tmp_path / "run"
    args = ["--data", str(SAMPLE), "--out", str(out), "--batch", "4", "--draws", "2", "--d-model", "32",
            "--layers", "1", "--val-fraction", "0.25", "--val-every", "100", "--no-progress", "--points", "16",
            "--train-text-layers", "2", "--threads", "1", "--steps", "2", "--lr", "1e-2"]
    assert train_main(args) == 2
    model, ckpt = load_checkpoint(out / "checkpoint.pt")
    tuned, pretrained = ckpt["text_encoder"], m.state_dict()
    changed = {k.split(".")[0] + ("." + k.split(".")[1] if k.startswith("layers.") else "")
               for k in tuned if not torch.equal(tuned[k], pretrained[k])}
    assert changed == {"layers.4", "layers.5"}, changed
    export(model, ckpt, tmp_path / "model", check=False)
    # model.pt keeps only what learned; the shipped encoder is the whole one, int8 by default.
    kept = torch.load(tmp_path / "model" / "model.pt", weights_only=False)["text_encoder"]
    assert {".".join(k.split(".")[:2]) for k in kept} == {"layers.4", "layers.5"}
    import onnx

    graph = onnx.load(str(tmp_path / "model" / "text_encoder.onnx"))
    assert any(n.op_type == "DynamicQuantizeLinear" for n in graph.graph.node)
    assert "(int8, this folder)" in {p.key: p.value for p in graph.metadata_props}["sport.text_encoder"]
    # Stage 2 goes on from the slim model.pt: the trained layers as trained, the rest pretrained.
    stage2 = ["--init-from", str(tmp_path / "model" / "model.pt"), "--steps", "1", "--lr", "0"]
    assert train_main([a if a != str(out) else str(tmp_path / "stage2") for a in args[:-4]] + stage2) == 1
    resumed = torch.load(tmp_path / "stage2" / "checkpoint.pt", weights_only=False)["text_encoder"]
    assert all(torch.equal(resumed[k], tuned[k]) for k in tuned)
    with pytest.raises(SystemExit):  # one of the two text-training flags, never both
        train_main(args + ["--train-text-encoder"])
    # Resuming with another text flag is refused (Adam's state would not match the parameters).
    i = args.index("--train-text-layers")
    without = args[:i] + args[i + 2:]
    for other in (["--train-text-layers", "1"], []):
        with pytest.raises(SystemExit, match="text"):
            train_main(without[:-4] + ["--steps", "3"] + other)


def test_decode_height_travels_in_the_metadata_and_model_pt_and_refuses_absolute_models(tmp_path):
    """`export --decode-height above-columns`: the graphs say `sport.height = above-columns`,
    `sport.config` keeps the trained target, and model.pt carries it on (a re-export and
    serve.py read it); an absolute-height model has no support to decode on."""
    import onnx
    from sport_train.export import load_checkpoint, main as export_main

    out = tmp_path / "run"
    common = ["--data", str(SAMPLE), "--batch", "4", "--draws", "2", "--d-model", "32", "--layers", "1",
              "--val-fraction", "0.25", "--val-every", "100", "--no-progress", "--points", "16", "--steps", "1"]
    assert train_main(common + ["--out", str(out), "--height", "above-support"]) == 1
    export_main(["--checkpoint", str(out / "checkpoint.pt"), "--out", str(tmp_path / "m"),
                 "--decode-height", "above-columns"])
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "m" / "denoiser.onnx")).metadata_props}
    assert meta["sport.height"] == "above-columns"
    assert json.loads(meta["sport.config"])["height"] == "above-support"
    _, again = load_checkpoint(tmp_path / "m" / "model.pt")
    assert again["decode_height"] == "above-columns"
    absolute = tmp_path / "abs"
    assert train_main(common + ["--out", str(absolute), "--height", "absolute"]) == 1
    with pytest.raises(SystemExit):
        export_main(["--checkpoint", str(absolute / "checkpoint.pt"), "--out", str(tmp_path / "a"),
                     "--decode-height", "above-columns"])


def test_relative_features_are_the_movable_pose_in_each_objects_frame():
    m = small_model(relative_poses=True)
    scale = torch.tensor(m.cfg.translation_scale_m)
    # Object 1 turned 90 degrees about z at (0.1, 0, 0); the movable 5 cm along world +y of it.
    poses = torch.zeros(1, 3, 9)
    poses[0, 0, :3] = torch.tensor([0.1, 0.05, 0.02]) / scale
    poses[0, 0, 3:] = torch.tensor([1.0, 0, 0, 0, 1.0, 0])  # movable unturned
    poses[0, 1, :3] = torch.tensor([0.1, 0.0, 0.0]) / scale
    poses[0, 1, 3:] = torch.tensor([0.0, 1.0, 0, -1.0, 0.0, 0])  # x axis -> world y
    types = torch.tensor([[M.MOVABLE, M.REFERENCE, M.EMPTY]])
    f = m.denoiser.relative_features(poses, types)
    assert f.shape == (1, 3, M.RELATIVE_DIM)
    # In the reference's frame the movable is 5 cm along its x and 2 cm up (x CLOUD_SCALE).
    assert torch.allclose(f[0, 1, :3], torch.tensor([0.05, 0.0, 0.02]) * M.CLOUD_SCALE, atol=1e-5)
    assert torch.allclose(f[0, 1, 3:6], (poses[0, 0, :3] - poses[0, 1, :3]), atol=1e-6)
    # The movable's x axis (world x) is the reference's -y; its y axis the reference's +x.
    assert torch.allclose(f[0, 1, 6:9], torch.tensor([0.0, -1.0, 0.0]), atol=1e-6)
    assert torch.allclose(f[0, 1, 9:12], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)
    assert torch.count_nonzero(f[0, 0]) == 0 and torch.count_nonzero(f[0, 2]) == 0


def _plain_then_gaining(tmp_path, flag, name):
    """A one-step run and its export, then a run with `flag` `--init-from` it at learning rate 0,
    which must predict as the plain one (the new layers' zero output): (the common flags, the
    plain model, the gaining model, its checkpoint, example inputs, their encoding, the gaining
    model's prediction)."""
    from sport_train.export import load_checkpoint

    common = ["--data", str(SAMPLE), "--batch", "4", "--draws", "2", "--d-model", "32", "--layers", "1",
              "--val-fraction", "0.25", "--val-every", "100", "--no-progress", "--points", "16", "--threads", "1"]
    assert train_main(common + ["--out", str(tmp_path / "plain"), "--steps", "1"]) == 1
    plain, ckpt = load_checkpoint(tmp_path / "plain" / "checkpoint.pt")
    export(plain, ckpt, tmp_path / "plain" / "model", check=False)
    assert train_main(common + ["--out", str(tmp_path / name), "--steps", "1", "--lr", "0", flag,
                                "--init-from", str(tmp_path / "plain" / "model" / "model.pt")]) == 1
    gained, gained_ckpt = load_checkpoint(tmp_path / name / "checkpoint.pt")
    ex = example_inputs(gained.cfg, 2, 5, 4, 16)
    with torch.no_grad():
        enc = plain.encoder(*[ex[k] for k in ENCODER_INPUTS])
        a = plain.predict_eps(*enc, ex["object_type"], ex["poses"], ex["t"])
        b = gained.predict_eps(*enc, ex["object_type"], ex["poses"], ex["t"],
                               clouds=ex["clouds"] if gained.cfg.clearance else None)
    assert torch.allclose(a, b, atol=1e-6)
    return common, plain, gained, gained_ckpt, ex, enc, b


def test_a_model_gaining_relative_poses_starts_as_the_model_it_came_from(tmp_path):
    """`--relative-poses --init-from` a model without it: the new layers' zero output leaves the
    prediction unchanged, so the fine-tune starts from the given model, not a perturbed one."""
    common, plain, rel, rel_ckpt, *_ = _plain_then_gaining(tmp_path, "--relative-poses", "rel")
    assert rel.cfg.relative_poses and not plain.cfg.relative_poses
    # The exported graphs compute the feature as PyTorch does (after it has learned something).
    torch.nn.init.normal_(rel.denoiser.relative_mlp[-1].weight, std=0.1)
    export(rel, rel_ckpt, tmp_path / "rel" / "model", check=False)
    assert check_parity(rel, tmp_path / "rel" / "model") < 2e-4
    # A checkpoint with the feature refuses to start a run without it (the weights do not fit).
    with pytest.raises(SystemExit, match="config"):
        train_main(common + ["--out", str(tmp_path / "back"), "--steps", "1",
                             "--init-from", str(tmp_path / "rel" / "model" / "model.pt")])


def test_table_outline_walks_the_rectangle_edge_counter_clockwise():
    """The numbers `table_outline_matches_the_python_twin` (src/model/sport.rs) pins too."""
    from sport_train.dataset import table_outline

    pts = table_outline((0.9, 0.7), 8)
    want = [[-0.45, -0.35], [-0.05, -0.35], [0.35, -0.35], [0.45, -0.05],
            [0.45, 0.35], [0.05, 0.35], [-0.35, 0.35], [-0.45, 0.05]]
    assert np.allclose(pts[:, :2], want, atol=1e-6) and np.all(pts[:, 2] == 0)
    # Every point on the edge, whatever the count.
    many = table_outline((0.9, 0.7), 128)
    on_x = np.isclose(np.abs(many[:, 0]), 0.45)
    on_y = np.isclose(np.abs(many[:, 1]), 0.35)
    assert np.all(on_x | on_y) and np.all(np.abs(many[:, :2]) <= [0.45 + 1e-6, 0.35 + 1e-6])


def test_the_table_slot_follows_each_instances_objects_and_is_not_a_support():
    """`--table-token`: one more slot right after each instance's objects (so the batches' trim
    of empty slots keeps it), type TABLE, at the table frame moved into the model frame like any
    object, its outline as the cloud; the height target ignores it (the table is z = 0)."""
    plain = PlacementData(SAMPLE, points=32, progress=False, frame="canonical", height="above-columns")
    table = PlacementData(SAMPLE, points=32, progress=False, frame="canonical", height="above-columns", table=True)
    k = (plain.types != 0).sum(1)
    rows = np.arange(plain.n)
    assert np.all(table.types[rows, k] == M.TABLE) and np.all((table.types == M.TABLE).sum(1) == 1)
    assert np.array_equal(np.delete(table.types, k + rows * table.types.shape[1]).reshape(plain.types.shape),
                          plain.types)
    # Same targets (the movable goal, its height above the seen support) with and without it.
    mov_a, mov_b = plain.types == M.MOVABLE, table.types == M.MOVABLE
    assert np.allclose(plain.poses[mov_a], table.poses[mov_b], atol=1e-6)
    # The table's pose is the world origin seen from the canonical frame: the reference's
    # position on the table, negated and turned.
    from sport_train.data import load_dataset
    from sport_train.frame import world_from_canonical

    tensors, _ = load_dataset(SAMPLE)
    types = tensors["object_type"].astype(np.int64)
    rot, origin = world_from_canonical(tensors["initial_pose"], types, tensors["camera_pose"])
    t = table.poses[rows, k]
    assert np.allclose(t[:, :3], np.einsum("nji,nj->ni", rot, -origin), atol=1e-5)
    assert np.allclose(table.clouds[rows, k][:, :, 2], 0) and np.allclose(np.abs(table.clouds[rows, k]).max(1)[:, :2],
                                                                          [0.45, 0.35], atol=0.02)
    batch = table.batch(np.arange(4))
    assert torch.all((batch["object_type"] == M.TABLE).sum(1) == 1)


def test_a_model_gaining_the_table_slot_starts_it_as_an_irrelevant_object(tmp_path):
    common = ["--data", str(SAMPLE), "--batch", "4", "--draws", "2", "--d-model", "32", "--layers", "1",
              "--val-fraction", "0.25", "--val-every", "100", "--no-progress", "--points", "16", "--threads", "1"]
    assert train_main(common + ["--out", str(tmp_path / "a"), "--steps", "2"]) == 2
    from sport_train.export import load_checkpoint

    model, ckpt = load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    export(model, ckpt, tmp_path / "a" / "model", check=False)
    assert train_main(common + ["--out", str(tmp_path / "b"), "--steps", "1", "--lr", "0", "--ema-decay", "0",
                                "--table-token", "--init-from", str(tmp_path / "a" / "model" / "model.pt")]) == 1
    b, bckpt = load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    emb = b.denoiser.type_emb.weight
    assert b.cfg.table_token and torch.equal(emb[M.TABLE], emb[M.IRRELEVANT])
    export(b, bckpt, tmp_path / "b" / "model", check=False)
    assert check_parity(b, tmp_path / "b" / "model") < 2e-4
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "b" / "model" / "denoiser.onnx")).metadata_props}
    assert meta["sport.table"] == "rectangle"
    # A model with the slot cannot seed a run without it.
    with pytest.raises(SystemExit):
        train_main(common + ["--out", str(tmp_path / "c"), "--steps", "1",
                             "--init-from", str(tmp_path / "b" / "model" / "model.pt")])


def _square(half_m, n=8):
    """An n x n grid of points over a square (object frame: centred), z = 0.02."""
    g = torch.linspace(-half_m, half_m, n)
    xy = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    return torch.cat([xy, torch.full((xy.shape[0], 1), 0.02)], -1)


def test_clearance_features_measure_where_the_movable_meets_each_object_in_the_table_plane():
    m = small_model(clearance=True)
    scale = torch.tensor(m.cfg.translation_scale_m)
    ab = m.denoiser.alpha_bars
    clouds = torch.stack([_square(0.03), _square(0.03), _square(0.03), torch.zeros(64, 3)])[None]
    types = torch.tensor([[M.MOVABLE, M.REFERENCE, M.IRRELEVANT, M.EMPTY]])
    ident = torch.tensor([1.0, 0, 0, 0, 1.0, 0])

    def feats(movable_xy, t):
        poses = torch.zeros(1, 4, 9)
        poses[..., 3:] = ident
        poses[0, 1, :3] = torch.tensor([0.0, 0.0, 0.0]) / scale
        poses[0, 2, :3] = torch.tensor([0.5, 0.0, 0.0]) / scale  # far away
        # x_t holds sqrt(ab_t) x the pose it stands for (the noise aside)
        poses[0, 0, :3] = torch.tensor([*movable_xy, 0.05]) / scale * ab[t - 1].sqrt()
        return m.denoiser.clearance_features(poses, types, clouds, torch.tensor([t]))[0]

    inside = feats((0.01, 0.0), 1)  # 1 cm into the reference's square
    assert inside.shape == (4, M.CLEARANCE_DIM)
    assert inside[1, 0] < 0.02 and inside[1, 1] > 0.5 and inside[1, 5] > 0.5  # within 2 mm: the grids interleave
    # The contact is on the movable's -x side (towards the reference), the rest is clear.
    assert inside[1, 3] < 0 and abs(float(inside[1, 4])) < 1e-3
    assert inside[2, 0] > 3.0 - 1e-6 and inside[2, 1] < 1e-6  # the far object: capped, untouched
    assert torch.count_nonzero(inside[0]) == 0 and torch.count_nonzero(inside[3]) == 0
    beside = feats((0.08, 0.0), 1)  # 2 cm clear of it
    assert abs(float(beside[1, 0]) - 0.2) < 1e-3 and beside[1, 1] < inside[1, 1]
    # Mid-way through the chain the scaled x_t still stands for the same place.
    assert torch.allclose(feats((0.08, 0.0), 15), beside, atol=1e-4)


def test_a_model_gaining_clearance_starts_as_the_model_it_came_from_and_exports_the_clouds_input(tmp_path):
    from sport_train.export import DENOISER_CLOUDS

    _, plain, clr, clr_ckpt, ex, enc, b = _plain_then_gaining(tmp_path, "--clearance", "clr")
    assert clr.cfg.clearance and not plain.cfg.clearance
    with torch.no_grad():
        with pytest.raises(ValueError, match="clouds"):
            clr.predict_eps(*enc, ex["object_type"], ex["poses"], ex["t"])
        # Once it has learned something the feature moves the prediction, and the exported
        # graph (which then takes the clouds) computes it as PyTorch does.
        torch.nn.init.normal_(clr.denoiser.clearance_mlp[-1].weight, std=0.1)
        c = clr.predict_eps(*enc, ex["object_type"], ex["poses"], ex["t"], clouds=ex["clouds"])
    assert not torch.allclose(b, c, atol=1e-3)
    export(clr, clr_ckpt, tmp_path / "clr" / "model", check=False)
    assert check_parity(clr, tmp_path / "clr" / "model") < 2e-4
    import onnxruntime as ort

    names = lambda f: [i.name for i in ort.InferenceSession(str(f), providers=["CPUExecutionProvider"]).get_inputs()]
    assert DENOISER_CLOUDS in names(tmp_path / "clr" / "model" / "denoiser.onnx")
    assert DENOISER_CLOUDS not in names(tmp_path / "plain" / "model" / "denoiser.onnx")


def test_a_soup_is_the_mean_of_its_runs_and_refuses_runs_that_do_not_fit(tmp_path):
    from sport_train.soup import soup

    a, b = small_model(seed=1), small_model(seed=2)
    for name, m in [("a", a), ("b", b)]:
        torch.save({"config": m.cfg.to_dict(), "model": m.state_dict(), "step": 5}, tmp_path / f"{name}.pt")
    mean, ckpt = soup([tmp_path / "a.pt", tmp_path / "b.pt"])
    for k, v in mean.state_dict().items():
        assert torch.allclose(v, (a.state_dict()[k] + b.state_dict()[k]) / 2, atol=1e-6), k
    assert ckpt["step"] == 5 and "text_encoder" not in ckpt
    other = M.SportModel(M.ModelConfig(d_model=32, shape_dim=16, heads=2, layers=1, ff=64, steps=20))
    torch.save({"config": other.cfg.to_dict(), "model": other.state_dict()}, tmp_path / "c.pt")
    with pytest.raises(ValueError, match="config"):
        soup([tmp_path / "a.pt", tmp_path / "c.pt"])
