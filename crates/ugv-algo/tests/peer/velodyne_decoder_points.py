#!/usr/bin/env python3
"""Decode Velodyne packets with the peer decoder velodyne_decoder and write its scans.

Input, one of:
  --pcap PATH      a capture, read with velodyne_decoder's own pcap iterator (dpkt)
  --packets PATH   packets as our test hands them over, to decode exactly the same set:
                   b"UGVPKT1\\n", then records of <f64 host time s><1206-byte payload>

Output (--out PATH), little endian:
  b"VDPTS1\\n\\0", u32 len + velodyne_decoder version (utf-8), u32 scan count, then per scan
  f64 host stamp s, f64 device stamp s, u32 point count, and per point
  f32 x, y, z, intensity, time, u16 ring, u16 0  (24 bytes)

velodyne_decoder's conventions, kept as is: ROS frame (x forward, y left, z up); `time` is
seconds relative to the scan's *device* stamp, which is the last packet's (its default
timestamp_first_packet=False); a scan ends with the packet whose last block crosses
`cut_angle`. Early VLP-16 firmware writes the HDL-32E's product id 0x21; velodyne_decoder
refuses that for Model.VLP16, so --model VLP16 rewrites byte 1205 to 0x22 first.
"""
import argparse
import struct
import sys
from importlib import metadata

import numpy as np
import velodyne_decoder as vd

PACKET = 1206


def packets_from_file(path):
    with open(path, "rb") as f:
        blob = f.read()
    if blob[:8] != b"UGVPKT1\n":
        sys.exit(f"{path}: not a UGVPKT1 packet file")
    rec = 8 + PACKET
    body = blob[8:]
    if len(body) % rec:
        sys.exit(f"{path}: {len(body)} bytes of records is not a multiple of {rec}")
    for i in range(0, len(body), rec):
        (host,) = struct.unpack_from("<d", body, i)
        yield host, body[i + 8 : i + rec]


def packets_from_pcap(path):
    for host, data in vd.util.iter_pcap(path):
        if len(data) == PACKET:
            yield host, bytes(data)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--pcap")
    src.add_argument("--packets")
    ap.add_argument("--out", required=True)
    ap.add_argument("--cut", type=float, default=180.0, help="cut angle, degrees")
    ap.add_argument("--model", default="VLP16", help="velodyne_decoder Model name")
    ap.add_argument("--min-range", type=float, default=0.1)
    ap.add_argument("--max-range", type=float, default=200.0)
    a = ap.parse_args(argv)

    model = getattr(vd.Model, a.model)
    cfg = vd.Config(model=model, cut_angle=a.cut, min_range=a.min_range, max_range=a.max_range)
    dec = vd.StreamDecoder(cfg)
    scans = []
    it = packets_from_pcap(a.pcap) if a.pcap else packets_from_file(a.packets)
    for host, data in it:
        if a.model == "VLP16" and data[1205] == 0x21:
            data = data[:1205] + b"\x22"
        r = dec.decode(host, data)
        if r is not None:
            scans.append(r)
    r = dec.finish()
    if r is not None:
        scans.append(r)

    version = metadata.version("velodyne-decoder").encode()
    with open(a.out, "wb") as f:
        f.write(b"VDPTS1\n\0")
        f.write(struct.pack("<I", len(version)) + version)
        f.write(struct.pack("<I", len(scans)))
        rec = np.dtype([("f", "<f4", 5), ("ring", "<u2"), ("pad", "<u2")])
        for stamp, pts in scans:
            out = np.zeros(len(pts), rec)
            P = vd.PointField
            out["f"] = pts[:, [P.x, P.y, P.z, P.intensity, P.time]]
            out["ring"] = pts[:, P.ring].astype(np.uint16)
            f.write(struct.pack("<ddI", stamp.host, stamp.device, len(pts)))
            f.write(out.tobytes())
    print(f"{len(scans)} scans, {sum(len(p) for _, p in scans)} points, velodyne-decoder {version.decode()}")


if __name__ == "__main__":
    main()
