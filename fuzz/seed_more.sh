#!/usr/bin/env bash
# Seeds for the mcap, rosbag2_metadata and velodyne_packet targets, from the fixtures.
set -euo pipefail
cd "$(dirname "$0")"
F=../fixtures
mkdir -p corpus/mcap corpus/rosbag2_metadata corpus/velodyne_packet
find "$F" -name '*.mcap' -size -1000k | while read -r f; do cp "$f" "corpus/mcap/seed-$(echo "$f" | tr / _)"; done
find "$F" -name 'metadata.yaml' | while read -r f; do cp "$f" "corpus/rosbag2_metadata/seed-$(echo "$f" | tr '/' '_')"; done
python3 - "$F" <<'PY'
import struct, sys, pathlib
F = pathlib.Path(sys.argv[1])
out = pathlib.Path("corpus/velodyne_packet")
for pcap in sorted((F / "pcap").glob("*.pcap")):
    b = pcap.read_bytes()
    pos, data, posn = 24, [], []
    while pos + 16 <= len(b):
        incl = struct.unpack_from("<I", b, pos + 8)[0]
        frame = b[pos + 16:pos + 16 + incl]
        if len(frame) == 42 + 1206:
            data.append(frame[42:])
        elif len(frame) == 42 + 512:
            posn.append(frame[42:])
        pos += 16 + incl
    for n in (1, 3, 12):
        if len(data) >= n:
            (out / f"seed-{pcap.stem}-{n}").write_bytes(b"".join(data[:n]))
    if posn:
        (out / f"seed-{pcap.stem}-position").write_bytes(posn[0])
PY
ls corpus/mcap | wc -l; ls corpus/rosbag2_metadata | wc -l; ls corpus/velodyne_packet | wc -l
