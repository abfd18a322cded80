"""The samples of a ugvdata dataset or release as a PyTorch dataset, normalised and corrupted
exactly as the manifest says.

    from ugvdata_dataset import UgvDataset
    train = UgvDataset("releases/corridor-steering-1.0.0", split="train")
    for epoch in range(20):
        train.set_epoch(epoch)                      # the manifest's failure schedule of `epoch`
        for s in torch.utils.data.DataLoader(train, batch_size=64, num_workers=2):
            s["rgb"], s["range"], s["steering"]     # 3×120×160, 1×16×900 float32; [-100, 100]
    val = UgvDataset(root, split="val", condition="lidar_only")   # camera failed

It reads the WebDataset shards (`webdataset`; PNG decoding through Pillow), normalises with
`stats.json` (the training split's per-channel mean and std: `rgb_*` over 0–255 pixels,
`range` over cells with a return; cells without one stay 0), and then zeroes the input the
schedule names for this epoch (`camera`: the image, `lidar`: the range image), after
normalisation as the study does. Evaluation splits take a `condition` from the manifest's
`evaluation_variants` (`both`, `camera_only`, `lidar_only`) instead. Epochs beyond the ones
the dataset stores re-derive the schedule by its documented rule from the training keys of
`index.parquet` (pyarrow); `schedule=False` yields the training samples uncorrupted. Without torch it is a plain iterable; with torch an
`IterableDataset` whose DataLoader workers each take every n-th shard.
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import webdataset as wds

try:  # torch is optional: the class is a plain iterable without it
    import torch
    from torch.utils.data import IterableDataset as _Base
except ImportError:  # pragma: no cover - exercised in CI's venv, which has no torch
    torch = None
    _Base = object

RGB_CHANNELS = ("rgb_r", "rgb_g", "rgb_b")


def schedule(keys, seed, epoch, fraction, camera_share):
    """docs/dataset.md: rank the training keys by sha256("{seed}:{epoch}:{key}") (ties by
    key); the first floor(n·fraction + 0.5) are corrupted, the first floor(c·share + 0.5) of
    those with the camera zeroed, the rest with the LiDAR zeroed."""
    ranked = sorted(keys, key=lambda k: (hashlib.sha256(f"{seed}:{epoch}:{k}".encode()).hexdigest(), k))
    c = int(len(keys) * fraction + 0.5)
    cam = int(c * camera_share + 0.5)
    return {k: "camera" if i < cam else "lidar" if i < c else "none" for i, k in enumerate(ranked)}


class UgvDataset(_Base):
    """One split of a ugvdata dataset or release directory."""

    def __init__(self, root, split="train", epoch=0, condition="both", schedule=True, to_tensor=None,
                 normalisation=None):
        """`normalisation` ({channel: {mean, std}}) replaces the dataset's own stats.json: a
        model trained elsewhere is fed inputs normalised with its training split's moments
        (its contract's `normalisation`), not with those of the data it is scored on."""
        self.root = Path(root)
        self.manifest = json.loads((self.root / "manifest.json").read_text())
        if self.manifest.get("schema") != "ugvdata/dataset/1":
            raise ValueError(f"{self.root}/manifest.json: not a ugvdata dataset manifest")
        if normalisation is None:
            stats = json.loads((self.root / "stats.json").read_text())
            normalisation = stats["normalisation"]["channels"]
        self.channels = normalisation
        if split not in self.manifest["splits"]:
            raise ValueError(f"no split {split!r} (splits: {', '.join(self.manifest['splits'])})")
        self.split = split
        variants = {v["name"]: v for v in self.manifest.get("evaluation_variants") or []}
        if condition != "both" and condition not in variants:
            raise ValueError(f"condition {condition!r}: expected one of both, {', '.join(variants) or '(none)'}")
        self.condition = condition
        self.zero_for_condition = set(variants.get(condition, {}).get("zero", []))
        self.shards = [str(self.root / s["path"]) for s in self.manifest["shards"]
                       if s["format"] == "webdataset" and s["split"] == split]
        if not self.shards:
            raise ValueError(f"{self.root}: no WebDataset shards of split {split!r} (built with --format parquet?)")
        self.epoch = epoch
        self.apply_schedule = schedule
        self.to_tensor = to_tensor if to_tensor is not None else torch is not None
        self._extra_epochs = {}

    def __len__(self):
        return self.manifest["splits"][self.split]["samples"]

    def set_epoch(self, epoch):
        """The failure schedule's epoch for the next pass (training split)."""
        self.epoch = epoch

    def _normalise_rgb(self, px):
        mean = np.array([self.channels[c]["mean"] for c in RGB_CHANNELS], np.float64)
        std = np.array([self.channels[c]["std"] for c in RGB_CHANNELS], np.float64)
        return ((px.astype(np.float64) - mean) / std).transpose(2, 0, 1).astype(np.float32)

    def _normalise_range(self, img):
        img = img.astype(np.float64)
        valid = img[0] > 0
        out = np.zeros_like(img)
        for c, name in enumerate(["range", "intensity"][: img.shape[0]]):
            st = self.channels[name]
            out[c] = np.where(valid, (img[c] - st["mean"]) / st["std"], 0.0)
        return out.astype(np.float32)

    def _corruption(self, key, meta):
        """What this epoch zeroes in a training sample."""
        stored = meta.get("corruption") or []
        if self.epoch < len(stored):
            return stored[self.epoch]
        fs = self.manifest.get("failure_schedule")
        if not fs or meta["split"] != fs["split"]:
            return "none"
        if self.epoch not in self._extra_epochs:
            import pyarrow.parquet as pq  # only for epochs the dataset does not store

            index = pq.read_table(self.root / self.manifest["sample_index"]["path"], columns=["key", "split"]).to_pylist()
            keys = [r["key"] for r in index if r["split"] == fs["split"]]
            self._extra_epochs[self.epoch] = schedule(keys, fs["seed"], self.epoch, fs["fraction"], fs["camera_share"])
        return self._extra_epochs[self.epoch][key]

    def _shards_of_this_worker(self):
        info = torch.utils.data.get_worker_info() if torch is not None else None
        if info is None:
            return self.shards
        return self.shards[info.id :: info.num_workers]

    def __iter__(self):
        shards = self._shards_of_this_worker()
        if not shards:
            return
        for s in wds.WebDataset(shards, shardshuffle=False, empty_check=False).decode("rgb8"):
            meta = s["json"]
            key = s["__key__"]
            out = {"key": key, "split": meta["split"], "drive": meta["drive"], "time_ns": meta["time_ns"]}
            zero = set(self.zero_for_condition)
            corruption = "none"
            if self.apply_schedule and meta["split"] == (self.manifest.get("failure_schedule") or {}).get("split"):
                corruption = self._corruption(key, meta)
                zero |= {"camera": {"rgb"}, "lidar": {"range"}}.get(corruption, set())
            out["corruption"] = corruption
            if "rgb.png" in s:
                rgb = self._normalise_rgb(s["rgb.png"])
                out["rgb"] = np.zeros_like(rgb) if "rgb" in zero else rgb
            if "range.npy" in s:
                rng = self._normalise_range(s["range.npy"])
                out["range"] = np.zeros_like(rng) if "range" in zero else rng
            if meta.get("steering") is not None:
                out["steering"] = np.float32(meta["steering"])
            if meta.get("class_index") is not None:
                out["class_index"] = meta["class_index"]
            if self.to_tensor:
                for k in ("rgb", "range"):
                    if k in out:
                        out[k] = torch.from_numpy(out[k])
            yield out
