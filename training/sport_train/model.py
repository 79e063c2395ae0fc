"""The SPORT goal-pose model (paper section III-B), split for CPU training and for Rust inference.

Two graphs:

- `SceneEncoder` (independent of the diffusion step, run once per scene): text hidden states of
  the frozen text encoder -> text tokens (+ position and "text" type embeddings); a camera token
  (the viewpoint, as the paper's extra token); a per-object shape feature from a point encoder
  over the object's partial cloud expressed in its own frame.
- `Denoiser` (run once per diffusion step): every object's pose (noisy for the noised objects,
  fixed for the others) through an MLP, concatenated with its shape feature, plus its type
  embedding (movable / reference / irrelevant); a timestep token; a transformer over
  [text, camera, timestep, objects]; a head that predicts the noise on each object's 9-D pose.

Only the noised objects' outputs enter the loss (by default only the movable one; the "free
reference poses" ablation noises the references too). The point encoder is either a PointNet
(shared MLP + max pool, the default) or a Point Cloud Transformer (`point_encoder="pct"`: kNN
neighbour embedding + offset-attention, as in the paper); the model card compares the two
trained on the same data for the same steps.

Poses are `frame_from_object` 9-vectors (the world, or the canonical scene frame of
`frame.py`) (translation, first two rotation columns). Translations
are divided per axis by `translation_scale_m` (x, y, z) so the data has about unit scale for
the DDPM (z is finer: resting heights matter to the millimetre).
"""
import math

import torch
from torch import nn
import torch.nn.functional as F

from .data import RELATIONS
from .support import HEIGHTS

TEXT_DIM = 384  # all-MiniLM-L6-v2 hidden size
POSE_DIM = 9
EMPTY, MOVABLE, REFERENCE, IRRELEVANT, TABLE = 0, 1, 2, 3, 4
# Learned type embeddings: 0 text, 1 movable, 2 reference, 3 irrelevant, 4 camera, 5 timestep
# (the denoiser's row 4 is the table slot's: the camera token is the encoder's).
TYPE_TEXT, TYPE_CAMERA, TYPE_TIME = 0, 4, 5
MAX_TEXT_TOKENS = 64
CLOUD_SCALE = 10.0  # object-frame clouds are ~0.1 m across: scale to ~unit
FRAMES = ("world", "canonical")  # see frame.py
PREDICTIONS = ("eps", "x0")
RELATION_COUNT = len(RELATIONS)  # the auxiliary loss's classes
ON_TOP_OF = RELATIONS.index("on_top_of")


def linear_betas(steps=200, beta_start=1e-4, beta_end=0.02):
    """DDPM's linear schedule, in float64 (the metadata and the Rust sampler use these values)."""
    if steps == 1:
        return torch.tensor([beta_start], dtype=torch.float64)
    return torch.linspace(beta_start, beta_end, steps, dtype=torch.float64)


def linear_schedule(cfg):
    """A config's DDPM schedule: (betas, their cumulative products of 1 - beta), each (T,)."""
    betas = linear_betas(cfg.steps, cfg.beta_start, cfg.beta_end)
    return betas, torch.cumprod(1.0 - betas, dim=0)


class ModelConfig:
    def __init__(self, d_model=128, shape_dim=64, heads=4, layers=4, ff=256, dropout=0.0,
                 steps=200, beta_start=1e-4, beta_end=0.02, translation_scale_m=(0.25, 0.25, 0.05),
                 point_encoder="pointnet", frame="world", prediction="eps", height="absolute",
                 relative_poses=False, table_token=False, clearance=False):
        if point_encoder not in POINT_ENCODERS:
            raise ValueError(f"point_encoder {point_encoder!r}: expected one of {sorted(POINT_ENCODERS)}")
        if frame not in FRAMES:
            raise ValueError(f"frame {frame!r}: expected one of {list(FRAMES)}")
        if prediction not in PREDICTIONS:
            raise ValueError(f"prediction {prediction!r}: expected one of {list(PREDICTIONS)}")
        self.d_model = d_model
        self.shape_dim = shape_dim
        self.heads = heads
        self.layers = layers
        self.ff = ff
        self.dropout = dropout
        self.steps = steps
        self.beta_start = beta_start
        self.beta_end = beta_end
        self.translation_scale_m = [float(v) for v in translation_scale_m]
        self.point_encoder = point_encoder
        # The poses' frame (`frame.py`; the data is transformed, the network is the same) and
        # what the head predicts: the noise (the paper) or the clean pose x0. Either way the
        # exported denoiser outputs the noise, so the Rust sampler runs Algorithm 1 unchanged.
        self.frame = frame
        self.prediction = prediction
        # What the movable pose's z means (support.py): the data is transformed, the network is
        # the same, and the Rust sampler decodes the height on the scene's clouds.
        if height not in HEIGHTS:
            raise ValueError(f"height {height!r}: expected one of {list(HEIGHTS)}")
        self.height = height
        # Each other object's token also reads where the (noisy) movable pose is relative to it
        # (`Denoiser.relative_features`): in the object's own frame, next to the shape feature of
        # its cloud in that frame, so "is the movable inside this object" is a local function
        # rather than a difference the attention must form from two absolute pose embeddings.
        self.relative_poses = bool(relative_poses)
        # One more object slot (type TABLE) holds the fitted table: its outline as the cloud, the
        # table frame as the pose. Without it the canonical frame (centred on the reference) says
        # nothing of where the table ends, and "in front of" a reference near the front edge
        # falls off it (dev seed 99, 2026-12-25: 20 of the committed model's 208 failures).
        # The network is the same: the denoiser's type row 4 is unused by the other slots.
        self.table_token = bool(table_token)
        # Each other object's token also reads how the movable's cloud, at the pose x_t stands
        # for, meets that object's cloud in the table plane (`Denoiser.clearance_features`):
        # the failures are centimetre overlaps with a neighbour's seen column (dev seed 99,
        # 2026-12-25), which the global shape features say only coarsely. The denoiser then also
        # takes the clouds (an input of the exported graph).
        self.clearance = bool(clearance)

    def to_dict(self):
        return dict(self.__dict__)

    @staticmethod
    def from_dict(d):
        # Checkpoints from before an option had its default (PointNet, world frame, epsilon):
        # missing keys take their defaults.
        return ModelConfig(**d)


def mlp(sizes, final_act=False):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or final_act:
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


class PointNet(nn.Module):
    """Shared per-point MLP and a max pool: (N, P, 3) -> (N, out)."""

    def __init__(self, out):
        super().__init__()
        self.point_mlp = mlp([3, 64, 128, 256], final_act=True)
        self.head = mlp([256, 128, out])

    def forward(self, points):
        return self.head(self.point_mlp(points * CLOUD_SCALE).amax(dim=1))


class OffsetAttention(nn.Module):
    """PCT's offset-attention layer: self-attention whose output replaces the input by
    `x + LBR(x - attention(x))`, with the attention map softmax-ed over keys and then
    l1-normalised over queries (PCT, Guo et al. 2021, eq. 9-10)."""

    def __init__(self, dim):
        super().__init__()
        self.qk = nn.Linear(dim, dim // 4, bias=False)  # shared query/key weights, as in PCT
        self.v = nn.Linear(dim, dim)
        self.trans = nn.Linear(dim, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x):
        q = self.qk(x)
        energy = q @ q.transpose(-1, -2)  # (N, P, P)
        attn = torch.softmax(energy, dim=-1)
        attn = attn / (1e-9 + attn.sum(dim=1, keepdim=True))
        y = attn.transpose(-1, -2) @ self.v(x)
        return x + F.gelu(self.norm(self.trans(x - y)))


def knn_indices(points, k):
    """Indices (N, P, k) of each point's k nearest neighbours (itself included)."""
    d = (points[:, :, None, :] - points[:, None, :, :]).pow(2).sum(-1)
    return torch.topk(d, k, dim=-1, largest=False).indices


def gather_neighbours(features, idx):
    """features (N, P, C), idx (N, P, k) -> (N, P, k, C). Indexes a flattened table: a gather on
    an expanded view makes backward allocate a dense multi-GB gradient (stack notes)."""
    n, p, c = features.shape
    k = idx.shape[-1]
    base = (torch.arange(n, device=idx.device) * p)[:, None, None]
    flat = features.reshape(n * p, c)
    return flat[(idx + base).reshape(-1)].reshape(n, p, k, c)


class PointCloudTransformer(nn.Module):
    """A Point Cloud Transformer sized for CPU: (N, P, 3) -> (N, out).

    Point embedding (shared MLP), one neighbour-embedding layer (kNN grouping: each point's
    feature from [f_j - f_i, f_i] over its k neighbours, max-pooled; PCT's local context), two
    offset-attention layers whose outputs are concatenated, a shared linear layer, and max +
    mean pooling. PCT's sampling step is skipped: clouds have only 128 points already."""

    def __init__(self, out, dim=64, k=16, layers=2):
        super().__init__()
        self.k = k
        self.embed = mlp([3, dim, dim], final_act=True)
        self.local = mlp([2 * dim, dim, dim], final_act=True)
        self.attention = nn.ModuleList([OffsetAttention(dim) for _ in range(layers)])
        self.fuse = mlp([dim * layers, 256], final_act=True)
        self.head = mlp([512, 128, out])

    def forward(self, points):
        x = points * CLOUD_SCALE
        f = self.embed(x)
        k = min(self.k, points.shape[1])
        nb = gather_neighbours(f, knn_indices(x, k))
        centre = f[:, :, None, :].expand_as(nb)
        f = self.local(torch.cat([nb - centre, centre], dim=-1)).amax(dim=2)
        outs = []
        for layer in self.attention:
            f = layer(f)
            outs.append(f)
        g = self.fuse(torch.cat(outs, dim=-1))
        return self.head(torch.cat([g.amax(dim=1), g.mean(dim=1)], dim=-1))


POINT_ENCODERS = {"pointnet": PointNet, "pct": PointCloudTransformer}


class SceneEncoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.d_model
        self.text_proj = nn.Linear(TEXT_DIM, d)
        self.text_pos = nn.Embedding(MAX_TEXT_TOKENS, d)
        self.type_emb = nn.Embedding(6, d)
        self.camera_mlp = mlp([POSE_DIM, d, d])
        self.points = POINT_ENCODERS[cfg.point_encoder](cfg.shape_dim)
        self.register_buffer("scale", torch.tensor(cfg.translation_scale_m, dtype=torch.float32), persistent=False)

    def context(self, text_hidden, text_mask, camera_pose):
        """Text tokens (+ position and type embeddings) and the camera token, with their mask."""
        length = text_hidden.shape[1]
        positions = torch.arange(length, device=text_hidden.device)
        text = self.text_proj(text_hidden) + self.text_pos(positions)[None] + self.type_emb.weight[TYPE_TEXT]
        cam_t = camera_pose[:, :3] / self.scale
        camera = self.camera_mlp(torch.cat([cam_t, camera_pose[:, 3:]], dim=-1)) + self.type_emb.weight[TYPE_CAMERA]
        context = torch.cat([text, camera[:, None]], dim=1)
        context_mask = torch.cat([text_mask, torch.ones_like(text_mask[:, :1])], dim=1)
        return context, context_mask

    def forward(self, text_hidden, text_mask, clouds, object_type, camera_pose):
        """text_hidden (B, L, 384) f32, text_mask (B, L) f32 (1 real, 0 padding), clouds
        (B, O, P, 3) in each object's frame, object_type (B, O) int64, camera_pose (B, 9)
        `world_from_camera` -> context (B, L + 1, d), context_mask (B, L + 1), shape (B, O, S)."""
        b = text_hidden.shape[0]
        context, context_mask = self.context(text_hidden, text_mask, camera_pose)
        o, p = clouds.shape[1], clouds.shape[2]
        shape = self.points(clouds.reshape(b * o, p, 3)).reshape(b, o, -1)
        shape = shape * (object_type != EMPTY).to(shape.dtype)[..., None]
        return context, context_mask, shape

    def encode_packed(self, text_hidden, text_mask, clouds, object_type, camera_pose):
        """Training path: the point encoder sees only real objects (empty slots skipped)."""
        context, context_mask = self.context(text_hidden, text_mask, camera_pose)
        real = object_type != EMPTY
        feats = self.points(clouds[real])
        shape = torch.zeros(real.shape + (feats.shape[-1],), dtype=feats.dtype, device=feats.device)
        shape[real] = feats
        return context, context_mask, shape


def timestep_features(t, dim):
    """Sinusoidal features of integer timesteps t (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.to(torch.float32)[:, None] * freqs[None]
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


class Block(nn.Module):
    """Pre-norm transformer layer with an explicit additive key mask (exports at any shape)."""

    def __init__(self, d, heads, ff, dropout):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d)
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Linear(ff, d))
        self.drop = nn.Dropout(dropout)

    def forward(self, x, key_bias):
        b, n, d = x.shape
        h = self.heads
        q, k, v = self.qkv(self.norm1(x)).reshape(b, n, 3, h, d // h).permute(2, 0, 3, 1, 4)
        scores = (q @ k.transpose(-1, -2)) / math.sqrt(d // h) + key_bias[:, None, None, :]
        attn = torch.softmax(scores, dim=-1)
        y = (attn @ v).transpose(1, 2).reshape(b, n, d)
        x = x + self.drop(self.out(y))
        return x + self.drop(self.ff(self.norm2(x)))


class Denoiser(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.pose_mlp = mlp([POSE_DIM, d, d - cfg.shape_dim])
        self.type_emb = nn.Embedding(6, d)
        self.time_mlp = mlp([d, d, d])
        self.blocks = nn.ModuleList([Block(d, cfg.heads, cfg.ff, cfg.dropout) for _ in range(cfg.layers)])
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, POSE_DIM)
        if cfg.relative_poses:
            self.relative_mlp = mlp([RELATIVE_DIM, d, d])
            # Zero last layer: a model fine-tuned from one without the feature starts as it was.
            nn.init.zeros_(self.relative_mlp[-1].weight)
            nn.init.zeros_(self.relative_mlp[-1].bias)
        if cfg.relative_poses or cfg.clearance:
            self.register_buffer("scale", torch.tensor(cfg.translation_scale_m, dtype=torch.float32),
                                 persistent=False)
        if cfg.clearance:
            self.clearance_mlp = mlp([CLEARANCE_DIM, d, d])
            nn.init.zeros_(self.clearance_mlp[-1].weight)  # starts as the model it came from
            nn.init.zeros_(self.clearance_mlp[-1].bias)
            self.register_buffer("alpha_bars", linear_schedule(cfg)[1], persistent=False)

    def clearance_features(self, poses, object_type, clouds, t):
        """Per object, how the movable's cloud at the pose the noisy x_t stands for (translation
        x_t / sqrt(ab_t), rotation from its columns) meets the object's cloud in the table plane:
        (B, O, CLEARANCE_DIM), zero on the movable's own slot, empty slots and the table. From the
        first CLEARANCE_POINTS points of each cloud (farthest-point order: a prefix is a coarser
        cover). Per movable point, d = distance in xy to the object's nearest point; features:
        min d (decimetres, capped at 3), the means of exp(-d / 1 cm) and exp(-d / 3 cm), where on
        the movable the contact is (the exp(-d / 1 cm)-weighted mean of its points about their
        centroid, model-frame xy, decimetres) and how much of the object is touched (the mean over
        its points of exp(-d' / 1 cm)). Constants of the inputs (no gradient flows into them)."""
        with torch.no_grad():
            p = min(clouds.shape[2], CLEARANCE_POINTS)
            pts = clouds[:, :, :p]
            movable = (object_type == MOVABLE).to(poses.dtype)  # (B, O)
            m = (poses * movable[..., None]).sum(1)  # (B, 9)
            pts_m = (pts * movable[..., None, None]).sum(1)  # (B, P, 3)
            ab = self.alpha_bars.to(poses.dtype)[t - 1][:, None]  # (B, 1)
            t_m = m[:, :3] / ab.sqrt() * self.scale  # metres
            q = torch.einsum("bij,bpj->bpi", rotation_from_6d(m[:, 3:6], m[:, 6:9]), pts_m)[..., :2] + t_m[:, None, :2]
            rot = rotation_from_6d(poses[..., 3:6], poses[..., 6:9])  # (B, O, 3, 3)
            w = torch.einsum("boij,bopj->bopi", rot, pts)[..., :2] + (poses[..., :2] * self.scale[:2])[:, :, None]
            # Squared distances (B, O, Pm, Pj) without a (.., 2) difference tensor.
            d2 = ((q * q).sum(-1)[:, None, :, None] + (w * w).sum(-1)[:, :, None, :]
                  - 2.0 * torch.einsum("bpi,boqi->bopq", q, w)).clamp(min=0.0)
            d = d2.amin(-1).sqrt()  # (B, O, Pm): each movable point to the object
            d_obj = d2.amin(-2).sqrt()  # (B, O, Pj): each of the object's points to the movable
            near1 = torch.exp(-d / 0.01)
            near3 = torch.exp(-d / 0.03)
            centred = q - q.mean(1, keepdim=True)  # (B, Pm, 2)
            where = torch.einsum("bop,bpi->boi", near1, centred) / near1.sum(-1, keepdim=True).clamp(min=1e-6)
            feats = torch.cat([(d.amin(-1, keepdim=True) * CLOUD_SCALE).clamp(max=3.0),
                               near1.mean(-1, keepdim=True), near3.mean(-1, keepdim=True),
                               where * CLOUD_SCALE, torch.exp(-d_obj / 0.01).mean(-1, keepdim=True)], dim=-1)
            keep = ((object_type != EMPTY) & (object_type != MOVABLE) & (object_type != TABLE)).to(poses.dtype)
            return feats * keep[..., None]

    def relative_features(self, poses, object_type):
        """Per object, where the movable pose is relative to it: (B, O, RELATIVE_DIM), zero on
        the movable's own slot and on empty slots. The movable's translation in the object's
        frame (metres x CLOUD_SCALE, the units of the clouds its shape feature read), the same
        difference in the model frame (normalised units) and the movable's rotation in the
        object's frame (two columns). Exports with elementary ops (no linalg cross)."""
        movable = (object_type == MOVABLE).to(poses.dtype)  # (B, O)
        m = (poses * movable[..., None]).sum(1, keepdim=True)  # (B, 1, 9): the one movable pose
        d_norm = m[..., :3] - poses[..., :3]
        d_m = d_norm * self.scale
        c0, c1 = _orthonormal_columns(poses[..., 3:6], poses[..., 6:9])
        c2 = _cross(c0, c1)
        mc0, mc1 = _orthonormal_columns(m[..., 3:6], m[..., 6:9])
        local = lambda v: torch.stack([(c0 * v).sum(-1), (c1 * v).sum(-1), (c2 * v).sum(-1)], dim=-1)
        feats = torch.cat([local(d_m) * CLOUD_SCALE, d_norm, local(mc0), local(mc1)], dim=-1)
        keep = ((object_type != EMPTY) & (object_type != MOVABLE)).to(poses.dtype)
        return feats * keep[..., None]

    def forward(self, context, context_mask, shape, object_type, poses, t, return_hidden=False, clouds=None):
        """poses (B, O, 9) normalised (translation / scale), t (B,) int64 in 1..T, clouds (B, O, P, 3)
        in object frames (the encoder's; read only with `cfg.clearance`) ->
        the head's output (B, O, 9): the noise or x0 (`cfg.prediction`); with `return_hidden`
        also the objects' final token states (B, O, d), for training-only auxiliary heads."""
        objects = torch.cat([shape, self.pose_mlp(poses)], dim=-1) + self.type_emb(object_type)
        if self.cfg.relative_poses:
            objects = objects + self.relative_mlp(self.relative_features(poses, object_type))
        if self.cfg.clearance:
            if clouds is None:
                raise ValueError("this denoiser reads the clouds (cfg.clearance): pass clouds=")
            objects = objects + self.clearance_mlp(self.clearance_features(poses, object_type, clouds, t))
        time = self.time_mlp(timestep_features(t, context.shape[-1])) + self.type_emb.weight[TYPE_TIME]
        x = torch.cat([context, time[:, None], objects], dim=1)
        real = torch.cat([context_mask, torch.ones_like(context_mask[:, :1]),
                          (object_type != EMPTY).to(context_mask.dtype)], dim=1)
        key_bias = (1.0 - real) * -1e9
        for block in self.blocks:
            x = block(x, key_bias)
        o = object_type.shape[1]
        hidden = self.norm(x[:, -o:])
        out = self.head(hidden)
        return (out, hidden) if return_hidden else out


class SportModel(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.encoder = SceneEncoder(cfg)
        self.denoiser = Denoiser(cfg)
        betas, alpha_bars = linear_schedule(cfg)
        self.register_buffer("betas", betas, persistent=False)
        self.register_buffer("alpha_bars", alpha_bars, persistent=False)

    def eps_from_output(self, out, poses, t):
        """The head's output -> predicted noise: identity for epsilon models; for x0 models
        eps = (x_t - sqrt(ab_t) x0) / sqrt(1 - ab_t) (what the exported graph computes)."""
        if self.cfg.prediction == "eps":
            return out
        ab = self.alpha_bars.to(out.dtype)[t - 1][:, None, None]
        return (poses - ab.sqrt() * out) / (1.0 - ab).sqrt()

    def predict_eps(self, context, context_mask, shape, object_type, poses, t, clouds=None):
        """The noise on every pose (B, O, 9), whatever the head predicts."""
        out = self.denoiser(context, context_mask, shape, object_type, poses, t, clouds=clouds)
        return self.eps_from_output(out, poses, t)


def normalise_poses(poses, scale):
    """Metres -> model units: translation / scale (per axis); rotation columns unchanged."""
    scale = torch.as_tensor(scale, dtype=poses.dtype, device=poses.device)
    return torch.cat([poses[..., :3] / scale, poses[..., 3:]], dim=-1)


def denormalise_poses(poses, scale):
    scale = torch.as_tensor(scale, dtype=poses.dtype, device=poses.device)
    return torch.cat([poses[..., :3] * scale, poses[..., 3:]], dim=-1)


def noise_poses(x0, noised, t, alpha_bars, eps):
    """Forward diffusion q(x_t | x_0) on the noised objects only; the others stay x0.
    x0 (B, O, 9), noised (B, O) bool, t (B,) 1-based, eps (B, O, 9)."""
    ab = alpha_bars[t - 1].to(x0.dtype)[:, None, None]
    xt = ab.sqrt() * x0 + (1.0 - ab).sqrt() * eps
    return torch.where(noised[..., None], xt, x0)


def diffusion_loss(model, batch, draws, generator=None, free_references=False, relation_head=None,
                   relation_weight=0.0, parts=None, physics_weight=0.0, physics_max_t=50,
                   physics_on_table_only=False):
    """L1 on the noised objects' prediction (the noise, or x0 for x0 models), `draws` noise
    draws per encoder pass. With a `relation_head` (training only, never exported) the movable
    token's final state also predicts the instruction's relation (`batch["relation"]`,
    cross-entropy x `relation_weight`): the model must read which side the text asks for.
    `parts`, a dict, receives the two terms. `physics_on_table_only`: the realism loss only on
    instances whose goal rests on the table (every relation but "on top of"), where a height
    above the seen support is the absolute height it reads (`--height above-support`)."""
    enc = model.encoder
    context, cmask, shape = enc.encode_packed(batch["text_hidden"], batch["text_mask"], batch["clouds"],
                                              batch["object_type"], batch["camera_pose"])
    rep = lambda x: x.repeat_interleave(draws, dim=0)
    context, cmask, shape = rep(context), rep(cmask), rep(shape)
    types = rep(batch["object_type"])
    x0 = normalise_poses(rep(batch["poses"]), model.cfg.translation_scale_m)
    noised = types == MOVABLE
    if free_references:
        noised = noised | (types == REFERENCE)
    n = types.shape[0]
    t = torch.randint(1, model.cfg.steps + 1, (n,), generator=generator, device=x0.device)
    eps = torch.randn(x0.shape, generator=generator, device=x0.device)
    xt = noise_poses(x0, noised, t, model.alpha_bars, eps)
    pred, hidden = model.denoiser(context, cmask, shape, types, xt, t, return_hidden=True,
                                  clouds=rep(batch["clouds"]) if model.cfg.clearance else None)
    target = eps if model.cfg.prediction == "eps" else x0
    err = (pred - target).abs().sum(-1) * noised.to(pred.dtype)
    loss = err.sum() / (noised.sum() * 9).clamp(min=1)
    if parts is not None:
        parts["pose"] = float(loss)
    if physics_weight > 0 and model.cfg.prediction == "x0":
        # Realism from what the model sees (training only): the predicted clean pose must not
        # enter the table or the other objects' observed boxes, and must rest on what is under
        # it; only late timesteps, where x0 is meant to be exact.
        late = (t <= physics_max_t).to(pred.dtype)
        if physics_on_table_only:
            late = late * (rep(batch["relation"]) != ON_TOP_OF).to(pred.dtype)
        pred_m = denormalise_poses(torch.where(noised[..., None], pred, x0), model.cfg.translation_scale_m)
        pen, sup = physics_terms(pred_m, rep(batch["clouds"]), types)
        phys = ((pen + sup) * late).sum() / late.sum().clamp(min=1)
        loss = loss + physics_weight * phys
        if parts is not None:
            parts["physics_m"] = float(phys)
    if relation_head is not None and relation_weight > 0:
        movable = hidden[types == MOVABLE]  # one movable per instance, in batch order
        logits = relation_head(movable)
        ce = F.cross_entropy(logits, rep(batch["relation"]))
        loss = loss + relation_weight * ce
        if parts is not None:
            parts["relation"] = float(ce)
    return loss


RELATIVE_DIM = 12  # Denoiser.relative_features
CLEARANCE_DIM = 6  # Denoiser.clearance_features
CLEARANCE_POINTS = 64


def _orthonormal_columns(a, b, eps=1e-6):
    """Gram-Schmidt of two 3-vectors (..., 3) -> the first two columns of a rotation."""
    c0 = a / a.norm(dim=-1, keepdim=True).clamp(min=eps)
    b = b - c0 * (c0 * b).sum(-1, keepdim=True)
    return c0, b / b.norm(dim=-1, keepdim=True).clamp(min=eps)


def _cross(a, b):
    """a x b over the last axis, in elementary ops (ONNX has no cross product)."""
    ax, ay, az = a.unbind(-1)
    bx, by, bz = b.unbind(-1)
    return torch.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], dim=-1)


def rotation_from_6d(a, b, eps=1e-6):
    """Differentiable Gram-Schmidt (torch twin of `pose.gram_schmidt`): (..., 3) x 2 -> (..., 3, 3)."""
    c0, c1 = _orthonormal_columns(a, b, eps)
    return torch.stack([c0, c1, _cross(c0, c1)], dim=-1)


def physics_terms(x0_m, clouds, types, upright_cos=0.9, float_tolerance_m=0.015):
    """What the observed scene says about a movable pose, per instance (training only, never
    exported): its points' penetration of the table (z < 0) and of every other object's box (the
    object-frame bounding box of its cloud, extended down to the table for upright objects), and
    how far its lowest point floats above what the boxes and the table put under its centre
    (beyond `float_tolerance_m`). x0_m (B, O, 9) poses in metres (table at z = 0, as in the canonical frame),
    clouds (B, O, P, 3) in object frames. Returns (penetration_m, support_m), each (B,): the
    penetration is the mean over the movable's deepest eighth of points."""
    rot = rotation_from_6d(x0_m[..., 3:6], x0_m[..., 6:9])  # (B, O, 3, 3)
    trans = x0_m[..., :3]
    movable = types == MOVABLE
    b = types.shape[0]
    idx = movable.float().argmax(1)
    ar = torch.arange(b, device=x0_m.device)
    r_m, t_m, pts_m = rot[ar, idx], trans[ar, idx], clouds[ar, idx]  # (B,3,3) (B,3) (B,P,3)
    q = torch.einsum("bij,bpj->bpi", r_m, pts_m) + t_m[:, None]  # movable points, model frame
    pen_table = torch.relu(-q[..., 2])  # (B, P)
    # Other objects' boxes in their own frames.
    other = (types != 0) & (types != TABLE) & ~movable  # the table is pen_table's
    lo = clouds.amin(2)
    hi = clouds.amax(2)
    upright = rot[..., 2, 2] > upright_cos
    table_in_obj = -trans[..., 2] / rot[..., 2, 2].clamp(min=1e-3)  # the table's z in the object frame
    lo_z = torch.where(upright, torch.minimum(lo[..., 2], table_in_obj), lo[..., 2])
    lo = torch.cat([lo[..., :2], lo_z[..., None]], -1)
    # q in each object's frame: R^T (q - t)
    qo = torch.einsum("boji,bopj->bopi", rot, q[:, None] - trans[:, :, None])  # (B, O, P, 3)
    inside = torch.minimum(qo - lo[:, :, None], hi[:, :, None] - qo).amin(-1)  # (B, O, P) > 0 inside
    pen_obj = (torch.relu(inside) * other[..., None].to(q.dtype)).amax(1)  # deepest, per point
    # The deepest eighth of the points: a contact is a few points deep, not the whole cloud.
    per_point = pen_table + pen_obj
    penetration = per_point.topk(max(1, per_point.shape[-1] // 8), dim=-1).values.mean(-1)
    # Support: the highest seen point of any object whose seen footprint (2 cm margin: the view
    # is partial) is under the movable's centre, else the table.
    centre = q.mean(1)  # (B, 3)
    wp = torch.einsum("boij,bopj->bopi", rot, clouds) + trans[:, :, None]  # (B, O, P, 3) model frame
    lo_w, hi_w = wp.amin(2), wp.amax(2)
    margin = 0.02
    over = ((centre[:, None, :2] >= lo_w[..., :2] - margin) & (centre[:, None, :2] <= hi_w[..., :2] + margin)).all(-1) & other
    support = torch.where(over, hi_w[..., 2], torch.zeros_like(hi_w[..., 2])).amax(1).clamp(min=0.0)
    # A soft minimum of the movable's heights (the lowest few points, not one outlier).
    lowest = -torch.logsumexp(-q[..., 2] / 0.003, dim=-1) * 0.003
    # Sinking in is the penetration term's; floating counts beyond what a partial view explains
    # (the lowest seen point of a resting object is up to ~1 cm above its base).
    return penetration, torch.relu(lowest - support - float_tolerance_m)


@torch.no_grad()
def sample(model, inputs, noise_init, noise_steps, noised=None):
    """Algorithm 1 (DDPM ancestral sampling), in float64 coefficients like the Rust sampler.
    inputs: the encoder inputs plus `poses` (B, O, 9, metres; the movable slot is ignored);
    noise_init (B, O, 9) and noise_steps (T, B, O, 9) standard normals (step t uses
    noise_steps[t - 1]; t = 1 adds none). Returns the trajectory (T + 1, B, O, 9) in metres,
    x_T first."""
    cfg = model.cfg
    context, cmask, shape = model.encoder(inputs["text_hidden"], inputs["text_mask"], inputs["clouds"],
                                          inputs["object_type"], inputs["camera_pose"])
    types = inputs["object_type"]
    if noised is None:
        noised = types == MOVABLE
    fixed = normalise_poses(inputs["poses"], cfg.translation_scale_m)
    x = torch.where(noised[..., None], noise_init, fixed)
    traj = [x]
    betas = model.betas
    alpha_bars = model.alpha_bars
    for t in range(cfg.steps, 0, -1):
        tt = torch.full((x.shape[0],), t, dtype=torch.int64)
        eps = model.predict_eps(context, cmask, shape, types, x, tt, clouds=inputs["clouds"]).to(torch.float64)
        a = 1.0 - betas[t - 1]
        ab = alpha_bars[t - 1]
        coef = (1.0 - a) / (1.0 - ab).sqrt()
        x_new = (x.to(torch.float64) - coef * eps) / a.sqrt()
        if t > 1:
            x_new = x_new + betas[t - 1].sqrt() * noise_steps[t - 1].to(torch.float64)
        x = torch.where(noised[..., None], x_new.to(torch.float32), fixed)
        traj.append(x)
    return denormalise_poses(torch.stack(traj), cfg.translation_scale_m)
