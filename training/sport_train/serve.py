"""Serve a PyTorch checkpoint to sport-viz live, with no export: the reference model server.

    python -m sport_train.serve --checkpoint ../models/sport-minilm/model.pt --port 7070
    sport-viz scenes/demo.mcap --cmd "..." --model tcp://127.0.0.1:7070

The protocol (docs/model-server.md, version 1) is plain TCP on loopback, stdlib only: each
message is a little-endian u32 header length, a JSON header, then the raw little-endian bytes of
the arrays the header lists (name, dtype float32/int64, shape), in order. sport-viz says
`hello`; the server answers with its kind (`diffusion`) and the `sport.*` metadata an exported
graph would carry; then per scene one `encode` (the encoder graph's inputs) and per diffusion
step one `denoise` (poses and t), answered with `eps`, so every step is still in the recording.
Each connection is served by its own thread (`sport-viz eval --threads N` opens N).

`--kind sampler` serves the same checkpoint as a sampler instead (what a one-shot regressor or
a sample-and-score method would be): one `sample` call returns K whole samples, each with a
score, and sport-viz records the candidates with their scores but no denoising steps. Here the
sampler is the training package's DDPM (`model.sample`) and a sample's score is how clean the model finds it (minus the
norm of its noise prediction at t = 1).

A checkpoint that fine-tuned its text encoder (`--train-text-layers`, `--train-text-encoder`:
model.pt carries `text_encoder`) computes its own text states from the `input_ids` the client
sends with `encode`, with the folder's `text_encoder.onnx` when there is one (what the Rust
sampler runs on the folder), else in PyTorch; the client's `text_hidden` (the frozen encoder's)
would not be what it was trained on.

`--fault` makes it misbehave on purpose, for the tests: wrong-shape, nan, slow, disconnect.
"""
import argparse
import json
import socket
import socketserver
import struct
import sys
import threading
import time

import numpy as np
import torch

from .export import load_checkpoint, metadata
from .model import denormalise_poses, normalise_poses, sample

PROTOCOL = "sport-viz-model"
VERSION = 1
DTYPES = {"float32": np.float32, "int64": np.int64}


def read_exact(sock, n):
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("peer closed the connection")
        buf += chunk
    return bytes(buf)


def read_message(sock):
    (n,) = struct.unpack("<I", read_exact(sock, 4))
    header = json.loads(read_exact(sock, n))
    arrays = {}
    for a in header.get("arrays", []):
        dtype = np.dtype(DTYPES[a["dtype"]]).newbyteorder("<")
        count = int(np.prod(a["shape"])) if a["shape"] else 1
        data = read_exact(sock, count * dtype.itemsize)
        arrays[a["name"]] = np.frombuffer(data, dtype=dtype).reshape(a["shape"])
    return header, arrays


def write_message(sock, header, arrays=()):
    header = dict(header)
    blobs = []
    header["arrays"] = []
    for name, a in arrays:
        a = np.ascontiguousarray(a)
        dtype = "float32" if a.dtype == np.float32 else "int64"
        a = a.astype("<f4" if dtype == "float32" else "<i8", copy=False)
        header["arrays"].append({"name": name, "dtype": dtype, "shape": list(a.shape)})
        blobs.append(a.tobytes())
    h = json.dumps(header).encode()
    sock.sendall(struct.pack("<I", len(h)) + h + b"".join(blobs))


class Handler(socketserver.BaseRequestHandler):
    def handle(self):
        model, meta, fault = self.server.model, self.server.meta, self.server.fault
        sock = self.request
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        scenes = {}
        denoised = 0
        try:
            while True:
                header, arrays = read_message(sock)
                kind = header.get("type")
                if kind == "hello":
                    if header.get("version") != VERSION:
                        write_message(sock, {"type": "error", "message": f"this server speaks version {VERSION}"})
                        return
                    write_message(sock, {"type": "hello", "protocol": PROTOCOL, "version": VERSION,
                                         "kind": self.server.kind, "name": self.server.name, "metadata": meta})
                elif kind == "encode":
                    if self.server.text is not None:
                        if "input_ids" not in arrays:
                            write_message(sock, {"type": "error", "message":
                                                 "this model fine-tuned its own text encoder: send input_ids with encode "
                                                 "(sport-viz does since 2026-12-22)"})
                            return
                        arrays["text_hidden"] = self.server.text(arrays["input_ids"])
                    t = {k: torch.from_numpy(arrays[k].copy()) for k in
                         ["text_hidden", "text_mask", "clouds", "object_type", "camera_pose"]}
                    with torch.no_grad():
                        context, cmask, shape = model.encoder(t["text_hidden"], t["text_mask"], t["clouds"],
                                                              t["object_type"], t["camera_pose"])
                    scenes[header["scene"]] = (context, cmask, shape, t)
                    while len(scenes) > 64:  # bounded: the oldest scenes go
                        scenes.pop(next(iter(scenes)))
                    write_message(sock, {"type": "encoded", "scene": header["scene"],
                                         "context_len": int(context.shape[1])})
                elif kind == "denoise":
                    context, cmask, shape, encoded = scenes[header["scene"]]
                    types = torch.from_numpy(arrays["object_type"].copy())
                    poses = torch.from_numpy(arrays["poses"].copy())
                    t = torch.from_numpy(arrays["t"].copy())
                    b = poses.shape[0]
                    started = time.perf_counter()
                    with torch.no_grad():
                        eps = model.predict_eps(context.expand(b, -1, -1), cmask.expand(b, -1), shape.expand(b, -1, -1),
                                                types, poses, t,
                                                clouds=encoded["clouds"].expand(b, -1, -1, -1)).numpy()
                    denoised += 1
                    if fault == "wrong-shape":
                        eps = eps[:, :, :7]
                    elif fault == "nan":
                        eps = eps * np.float32("nan")
                    elif fault == "slow":
                        time.sleep(3600)
                    elif fault == "disconnect" and denoised == 3:
                        return
                    # compute_secs: the network's own time, so the client can tell the transport's.
                    write_message(sock, {"type": "eps", "compute_secs": time.perf_counter() - started},
                                  [("eps", eps.astype(np.float32))])
                elif kind == "sample" and self.server.kind == "sampler":
                    poses, scores = sample_scene(model, scenes[header["scene"]], arrays, int(header["samples"]),
                                                 int(header.get("seed", 0)))
                    if fault == "wrong-shape":
                        scores = scores[:-1]
                    write_message(sock, {"type": "samples"}, [("poses", poses), ("scores", scores)])
                else:
                    write_message(sock, {"type": "error", "message": f"unknown message type {kind!r}"})
        except (ConnectionError, OSError):
            return
        except Exception as e:  # answer with the error, then close: the client reports it
            try:
                write_message(sock, {"type": "error", "message": f"{type(e).__name__}: {e}"})
            except OSError:
                pass


@torch.no_grad()
def sample_scene(model, scene, arrays, k, seed):
    """K samples of the noised slots by the training package's own Algorithm 1
    (`model.sample`, the sampler the Rust one is pinned to), returned in the normalised model
    frame the client sent, each scored by how clean the model finds it."""
    context, cmask, shape, encoder_inputs = scene
    scale = model.cfg.translation_scale_m
    types = torch.from_numpy(arrays["object_type"].copy()).expand(k, -1)
    fixed = denormalise_poses(torch.from_numpy(arrays["poses"].copy()), scale).expand(k, -1, -1)
    noised_slots = torch.from_numpy(arrays["noised"].copy())
    noised = torch.zeros(types.shape, dtype=torch.bool)
    noised[:, noised_slots] = True
    inputs = {name: v.expand(k, *v.shape[1:]) for name, v in encoder_inputs.items()}
    inputs["object_type"], inputs["poses"] = types, fixed
    g = torch.Generator().manual_seed(seed)
    noise_init = torch.randn(fixed.shape, generator=g)
    noise_steps = torch.randn((model.cfg.steps, *fixed.shape), generator=g)
    x = normalise_poses(sample(model, inputs, noise_init, noise_steps, noised)[-1], scale)
    ctx, cm, sh = context.expand(k, -1, -1), cmask.expand(k, -1), shape.expand(k, -1, -1)
    eps = model.predict_eps(ctx, cm, sh, types, x, torch.ones(k, dtype=torch.int64), clouds=inputs["clouds"])
    scores = -eps[:, noised_slots].flatten(1).norm(dim=1)
    return x[:, noised_slots].numpy().astype(np.float32), scores.numpy().astype(np.float32)


class Server(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True


def own_text_encoder(checkpoint, ckpt):
    """ids (1, L) int64 -> states (1, L, 384) float32, for a checkpoint that fine-tuned its text
    encoder; None for one that reads the frozen encoder's states."""
    if "text_encoder" not in ckpt:
        return None
    from pathlib import Path

    onnx = Path(checkpoint).with_name("text_encoder.onnx")
    if onnx.exists():
        import onnxruntime as ort

        session = ort.InferenceSession(str(onnx), providers=["CPUExecutionProvider"])
        lock = threading.Lock()  # one session, many connections

        def run(ids):
            ids = np.ascontiguousarray(ids, dtype=np.int64)
            with lock:
                (h,) = session.run(["last_hidden_state"], {"input_ids": ids, "attention_mask": np.ones_like(ids),
                                                           "token_type_ids": np.zeros_like(ids)})
            return h.astype(np.float32)
        return run
    from .bert import MiniLM

    m = MiniLM.pretrained_with(ckpt["text_encoder"]).eval()

    def run(ids):
        ids = torch.from_numpy(np.ascontiguousarray(ids, dtype=np.int64))
        with torch.no_grad():
            return m(ids, torch.ones_like(ids), torch.zeros_like(ids)).numpy()
    return run


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", required=True, help="model.pt of an exported folder, or a training checkpoint.pt")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=7070, help="0: any free port (printed)")
    p.add_argument("--guidance", type=float, default=None,
                   help="default physics-guidance scale to announce (metadata sport.guidance), as export.py --guidance")
    p.add_argument("--threads", type=int, default=1, help="torch threads per request")
    p.add_argument("--kind", choices=["diffusion", "sampler"], default="diffusion",
                   help="answer each denoising step (diffusion) or whole scored samples (sampler)")
    p.add_argument("--fault", choices=["wrong-shape", "nan", "slow", "disconnect"], default=None,
                   help="misbehave on purpose (tests)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    model, ckpt = load_checkpoint(args.checkpoint)
    extra = {"sport.guidance": repr(float(args.guidance))} if args.guidance is not None else {}
    server = Server((args.host, args.port), Handler)
    server.model, server.meta, server.fault = model, metadata(model, ckpt, extra), args.fault
    server.name, server.kind = args.checkpoint, args.kind
    server.text = own_text_encoder(args.checkpoint, ckpt)
    host, port = server.server_address[:2]
    print(f"sport-viz model server: listening on tcp://{host}:{port}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    sys.exit(main())
