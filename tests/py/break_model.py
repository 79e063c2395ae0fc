"""Copies a model folder broken in three ways that `sport-viz model check` must each name: the
denoiser loses its `sport.betas` metadata, its `poses` input gets a fixed batch axis of 2, and
both graphs' `sport.shape_dim` metadata says 65 where their shape features are 64 wide.

usage: break_model.py SRC_DIR DST_DIR
"""
import shutil
import sys
from pathlib import Path

import onnx

src, dst = Path(sys.argv[1]), Path(sys.argv[2])
shutil.copytree(src, dst, dirs_exist_ok=True)

den = onnx.load(dst / "denoiser.onnx")
keep = [p for p in den.metadata_props if p.key != "sport.betas"]
del den.metadata_props[:]
den.metadata_props.extend(keep)
poses = next(i for i in den.graph.input if i.name == "poses")
poses.type.tensor_type.shape.dim[0].dim_value = 2


def widen(model):
    for p in model.metadata_props:
        if p.key == "sport.shape_dim":
            p.value = "65"


widen(den)
onnx.save(den, dst / "denoiser.onnx")
enc = onnx.load(dst / "encoder.onnx")
widen(enc)
onnx.save(enc, dst / "encoder.onnx")
