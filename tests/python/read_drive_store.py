#!/usr/bin/env python3
"""Reads a drive store with other tools only (pyarrow for the tables, zstandard + struct for
the blob files, following docs/drive-store.md) and checks it against what the peers wrote
(fixtures/peer-written/expected.json). Exit 0 when everything matches.

Usage: read_drive_store.py DRIVE_DIR EXPECTED_JSON
Needs: pyarrow, zstandard (tests/python/requirements.txt).
"""
import hashlib
import json
import struct
import sys
from pathlib import Path

import pyarrow.parquet as pq
import zstandard

MAGIC = b"UGVBLOB1"


class Blobs:
    """The blob file format of docs/drive-store.md, implemented from the spec."""

    def __init__(self, path: Path):
        self.data = path.read_bytes()
        assert self.data[:8] == MAGIC and self.data[-8:] == MAGIC, f"{path}: bad magic"
        (n,) = struct.unpack_from("<I", self.data, len(self.data) - 12)
        start = len(self.data) - 12 - 20 * n
        self.index = [struct.unpack_from("<QIII", self.data, start + 20 * i) for i in range(n)]
        self.cache = {}

    def get(self, chunk: int, offset: int, length: int) -> bytes:
        if chunk not in self.cache:
            off, csize, rsize, codec = self.index[chunk]
            stored = self.data[off:off + csize]
            raw = stored if codec == 0 else zstandard.ZstdDecompressor().decompress(stored, max_output_size=rsize)
            assert len(raw) == rsize
            self.cache = {chunk: raw}
        return self.cache[chunk][offset:offset + length]


def num(v):
    return float(v) if isinstance(v, str) else v


def main() -> int:
    drive, expected = Path(sys.argv[1]), json.loads(Path(sys.argv[2]).read_text())
    manifest = json.loads((drive / "drive.json").read_text())
    checked = 0
    for name, s in manifest["streams"].items():
        table = pq.read_table(drive / s["table"])
        assert table.num_rows == s["rows"], (name, table.num_rows, s["rows"])
        exp = expected["topics"][s["topic"]]
        msgs = exp["messages"]
        if s["kind"] not in ("tf", "velodyne_scan"):
            assert table.num_rows == len(msgs), (name, table.num_rows, len(msgs))
        cols = table.to_pydict()
        if s["kind"] not in ("tf", "velodyne_scan"):
            assert cols["log_time_ns"] == [m["log_time_ns"] for m in msgs], name
        if s["kind"] == "odometry":
            for i, m in enumerate(msgs):
                f = m["fields"]
                assert cols["x"][i] == num(f["pose.position.x"]), (name, i)
                assert cols["pose_covariance"][i] == [num(x) for x in f["pose_covariance"]], (name, i)
                assert cols["header_stamp_ns"][i] == f["header.stamp_ns"], (name, i)
            checked += 1
        if s["kind"] == "compressed_image":
            blobs = Blobs(drive / s["blob"])
            for i, m in enumerate(msgs):
                data = blobs.get(cols["blob_chunk"][i], cols["blob_offset"][i], cols["blob_len"][i])
                f = m["fields"]
                assert hashlib.sha256(data).hexdigest() == f["data.sha256"], (name, i)
                assert cols["format"][i] == f["format"], (name, i)
            checked += 1
        if s["kind"] == "velodyne_scan":
            blobs = Blobs(drive / s["blob"])
            want = [(m["fields"][f"packets.{k}.stamp_ns"], m["fields"][f"packets.{k}.data.sha256"])
                    for m in msgs for k in range(m["fields"]["packets.len"])]
            assert len(want) == table.num_rows, name
            for i, (stamp, sha) in enumerate(want):
                data = blobs.get(cols["blob_chunk"][i], cols["blob_offset"][i], cols["blob_len"][i])
                assert hashlib.sha256(data).hexdigest() == sha, (name, i)
                assert cols["packet_stamp_ns"][i] == stamp, (name, i)
            checked += 1
    assert checked >= 3, f"only {checked} streams checked"
    print(f"ok: {len(manifest['streams'])} tables read by pyarrow, {checked} streams checked value by value")
    return 0


if __name__ == "__main__":
    sys.exit(main())
