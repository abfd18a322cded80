"""What the training scripts share: loading a split into memory, the ONNX contract, the card."""
import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ugvdata_dataset import UgvDataset  # noqa: E402

CONTRACT_SCHEMA = "ugvdata/model-contract/1"


def load_split(root, split, condition="both", normalisation=None):
    """Every sample of a split, normalised (with the dataset's training statistics, or the
    given ones) and uncorrupted."""
    ds = UgvDataset(root, split=split, condition=condition, schedule=False, to_tensor=False,
                    normalisation=normalisation)
    keys, rgb, rng, steer, cls, drives = [], [], [], [], [], []
    for s in ds:
        keys.append(s["key"])
        drives.append(s["drive"])
        if "rgb" in s:
            rgb.append(s["rgb"])
        if "range" in s:
            rng.append(s["range"])
        steer.append(s.get("steering", np.nan))
        cls.append(s.get("class_index", -1))
    return {
        "keys": keys,
        "drives": drives,
        "rgb": np.stack(rgb) if rgb else None,
        "range": np.stack(rng) if rng else None,
        "steering": np.asarray(steer, np.float32),
        "class_index": np.asarray(cls, np.int64),
        "dataset": ds,
    }


def dataset_identity(root):
    """The dataset a model was trained on: its manifest's sha256 and inputs_hash."""
    m = Path(root) / "manifest.json"
    manifest = json.loads(m.read_text())
    return {
        "name": manifest.get("pipeline", {}).get("name"),
        "manifest_sha256": hashlib.sha256(m.read_bytes()).hexdigest(),
        "inputs_hash": manifest.get("inputs_hash"),
        "samples": manifest.get("samples"),
    }


def normalisation(root, names):
    """The training split's moments the model expects its inputs normalised with."""
    ch = json.loads((Path(root) / "stats.json").read_text())["normalisation"]["channels"]
    return {n: {"mean": ch[n]["mean"], "std": ch[n]["std"]} for n in names}


def write_onnx(model, example, path, contract, input_names, output_names):
    """Exports with a fixed opset, a dynamic batch axis and the contract in metadata_props."""
    import onnx
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model.eval()
    torch.onnx.export(
        model, example, str(path), input_names=input_names, output_names=output_names,
        dynamic_axes={n: {0: "N"} for n in input_names + output_names}, opset_version=17,
        do_constant_folding=True, dynamo=False,
    )
    m = onnx.load(str(path))
    m.producer_name = "ugvdata examples/train"
    del m.metadata_props[:]
    for k, v in (("ugvdata.contract", json.dumps(contract, sort_keys=True)),):
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, str(path))
    return hashlib.sha256(path.read_bytes()).hexdigest()


def environment():
    import torch

    return {"python": platform.python_version(), "torch": torch.__version__,
            "numpy": np.__version__, "machine": platform.machine()}
