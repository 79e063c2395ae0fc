"""Copies a model folder with one graph's first output multiplied by a constant (NaN or Inf), so
the tests can check that a model producing non-finite numbers is a clear error naming the graph,
never a NaN in a recording.

usage: poison_model.py SRC_DIR DST_DIR GRAPH VALUE   (GRAPH: encoder | denoiser; VALUE: nan | inf)
"""

import shutil
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import helper, numpy_helper

src, dst, graph, value = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3], sys.argv[4]
shutil.copytree(src, dst, dirs_exist_ok=True)
path = dst / f"{graph}.onnx"
model = onnx.load(path)
out = model.graph.output[0]
raw = out.name + "_before_poison"
for node in model.graph.node:
    node.output[:] = [raw if o == out.name else o for o in node.output]
const = numpy_helper.from_array(np.array(float(value), dtype=np.float32), "poison_value")
model.graph.initializer.append(const)
model.graph.node.append(helper.make_node("Mul", [raw, "poison_value"], [out.name]))
onnx.checker.check_model(model)
onnx.save(model, path)
