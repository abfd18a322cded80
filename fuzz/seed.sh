#!/usr/bin/env bash
# Builds the seed corpora under fuzz/corpus/<target>/ from the repository's fixtures:
#   ros1bag        fixtures/ros1/*.bag under 1 MB, plus cut and mutated variants
#   pcap           fixtures/pcap/*.pcap, plus short, big-endian, nanosecond, pcapng and cut variants
#   msg_definition "<type>\n<definition>" from every fixture bag and tests/peer_msgs/messages.json
#   msg_decode     "<selector byte><payload>" from fixture bag messages and messages.json cases
# Re-running replaces only the seed files (named seed-*); whatever libFuzzer added stays.
# Needs python3 (standard library only).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(dirname "$here")"
mkdir -p "$here"/corpus/{ros1bag,pcap,msg_definition,msg_decode}
find "$here/corpus" -name 'seed-*' -delete

python3 - "$root" "$here/corpus" <<'PY'
import bz2, hashlib, json, os, struct, sys

root, out = sys.argv[1], sys.argv[2]
LIMIT = 1 << 20  # containers above 1 MB fuzz too slowly to be worth seeding whole

# Must match TYPES in fuzz_targets/msg_decode.rs: selector byte = 2 * index + (1 if CDR).
TYPES = """builtin_interfaces/Time builtin_interfaces/Duration std_msgs/Header std_msgs/String
std_msgs/Float32 std_msgs/Float64 std_msgs/Int32 std_msgs/Bool geometry_msgs/Vector3
geometry_msgs/Point geometry_msgs/Quaternion geometry_msgs/Pose geometry_msgs/PoseStamped
geometry_msgs/PoseWithCovariance geometry_msgs/PoseWithCovarianceStamped geometry_msgs/Twist
geometry_msgs/TwistStamped geometry_msgs/TwistWithCovariance geometry_msgs/Transform
geometry_msgs/TransformStamped sensor_msgs/Image sensor_msgs/CompressedImage sensor_msgs/PointField
sensor_msgs/PointCloud2 sensor_msgs/Imu sensor_msgs/RegionOfInterest sensor_msgs/CameraInfo
sensor_msgs/NavSatStatus sensor_msgs/NavSatFix sensor_msgs/MagneticField nav_msgs/Odometry
tf2_msgs/TFMessage rcl_interfaces/Log velodyne_msgs/VelodynePacket velodyne_msgs/VelodyneScan""".split()
ALIASES = {"tf/tfMessage": "tf2_msgs/TFMessage"}


def put(target, tag, data):
    """Writes one seed, named by content so duplicates collapse."""
    if isinstance(data, str):
        data = data.encode()
    name = f"seed-{tag}-{hashlib.sha1(data).hexdigest()[:12]}"
    with open(os.path.join(out, target, name), "wb") as f:
        f.write(data)


def norm(t):
    parts = t.strip().split("/")
    t = f"{parts[0]}/{parts[2]}" if len(parts) == 3 and parts[1] == "msg" else t.strip()
    return ALIASES.get(t, t)


def selector(msg_type, cdr):
    t = norm(msg_type)
    return None if t not in TYPES else bytes([2 * TYPES.index(t) + (1 if cdr else 0)])


# ---------------------------------------------------------------- ROS1 bags

def fields(h):
    p, out = 0, {}
    while p + 4 <= len(h):
        n = struct.unpack_from("<I", h, p)[0]
        k, _, v = h[p + 4 : p + 4 + n].partition(b"=")
        out.setdefault(k, v)
        p += 4 + n
    return out


def records(b, p=0):
    """(start, end, header bytes, header fields, data) of each complete record from p."""
    while p + 4 <= len(b):
        hl = struct.unpack_from("<I", b, p)[0]
        q = p + 4 + hl
        if q + 4 > len(b):
            return
        dl = struct.unpack_from("<I", b, q)[0]
        if q + 4 + dl > len(b):
            return
        yield p, q + 4 + dl, b[p + 4 : q], fields(b[p + 4 : q]), b[q + 4 : q + 4 + dl]
        p = q + 4 + dl


def header_block(pairs):
    h = b""
    for k, v in pairs:
        f = k + b"=" + v
        h += struct.pack("<I", len(f)) + f
    return h


def record(pairs, data):
    h = header_block(pairs)
    return struct.pack("<I", len(h)) + h + struct.pack("<I", len(data)) + data


def set_field(header, name, value):
    """Header bytes with one field's value replaced (same length)."""
    p = 0
    while p + 4 <= len(header):
        n = struct.unpack_from("<I", header, p)[0]
        if header[p + 4 : p + 4 + n].startswith(name + b"="):
            s = p + 4 + len(name) + 1
            return header[:s] + value + header[s + len(value) :]
        p += 4 + n
    return header


def chunk_payload(h, d):
    c = h.get(b"compression", b"none")
    if c == b"none":
        return d
    if c == b"bz2":
        try:
            return bz2.decompress(d)
        except Exception:
            return None
    return None  # lz4 is not in the standard library


def xxh32(data, seed=0):
    """XXH32, for the LZ4 frame header checksum."""
    P1, P2, P3, P4, P5, M = 2654435761, 2246822519, 3266489917, 668265263, 374761393, 0xFFFFFFFF
    rotl = lambda x, r: ((x << r) | (x >> (32 - r))) & M
    n, p = len(data), 0
    if n >= 16:
        v = [(seed + P1 + P2) & M, (seed + P2) & M, seed, (seed - P1) & M]
        while p + 16 <= n:
            for i in range(4):
                lane = struct.unpack_from("<I", data, p + 4 * i)[0]
                v[i] = rotl((v[i] + lane * P2) & M, 13) * P1 & M
            p += 16
        h = (rotl(v[0], 1) + rotl(v[1], 7) + rotl(v[2], 12) + rotl(v[3], 18)) & M
    else:
        h = (seed + P5) & M
    h = (h + n) & M
    while p + 4 <= n:
        h = rotl((h + struct.unpack_from("<I", data, p)[0] * P3) & M, 17) * P4 & M
        p += 4
    while p < n:
        h = rotl((h + data[p] * P5) & M, 11) * P1 & M
        p += 1
    h ^= h >> 15; h = h * P2 & M; h ^= h >> 13; h = h * P3 & M; h ^= h >> 16
    return h


def lz4_frame(data):
    """An LZ4 frame (as roslz4 writes) of literal-only blocks: valid, if not small; the
    fuzzer finds matches by mutation. The python standard library has no lz4."""
    flg, bd = 0x60, 0x40  # version 1, independent blocks, 64 KiB max block
    out = b"\x04\x22\x4d\x18" + bytes([flg, bd, (xxh32(bytes([flg, bd])) >> 8) & 0xFF])
    for i in range(0, len(data), 65535):
        lit = data[i : i + 65535]
        n, tok = len(lit), b""
        if n >= 15:
            rest = n - 15
            tok = bytes([0xF0]) + b"\xff" * (rest // 255) + bytes([rest % 255])
        else:
            tok = bytes([n << 4])
        block = tok + lit
        out += struct.pack("<I", len(block)) + block
    return out + bytes(4)


MAGIC = b"#ROSBAG V2.0\n"


def bag_parts(b):
    recs = list(records(b, len(MAGIC)))
    hdr = next((r for r in recs if r[3].get(b"op") == b"\x03"), None)
    chunks = [r for r in recs if r[3].get(b"op") == b"\x05"]
    conns = [r for r in recs if r[3].get(b"op") == b"\x07"]
    infos = [r for r in recs if r[3].get(b"op") == b"\x06"]
    return recs, hdr, chunks, conns, infos


def time_of(h, name):
    return h.get(name, bytes(8))[:8].ljust(8, b"\0")


def as_ns(t):
    sec, nsec = struct.unpack("<II", t)
    return sec * 10**9 + nsec


def small_indexed_bag(b, keep, compression=None):
    """A valid indexed bag of one chunk: the first chunk's connections and its first `keep`
    messages, recompressed (none or bz2), with index data, connections and chunk info."""
    recs, hdr, chunks, conns, _ = bag_parts(b)
    if not (hdr and chunks):
        return None
    h = chunks[0][3]
    inner = chunk_payload(h, chunks[0][4])
    if inner is None:
        return None
    comp = compression or h.get(b"compression", b"none")
    body, index, n = b"", {}, 0
    t_lo = t_hi = None
    for s, e, _, f, _ in records(inner):
        op = f.get(b"op")
        if op == b"\x02":
            if n >= keep:
                continue
            n += 1
            t = time_of(f, b"time")
            t_lo = t if t_lo is None or as_ns(t) < as_ns(t_lo) else t_lo
            t_hi = t if t_hi is None or as_ns(t) > as_ns(t_hi) else t_hi
            index.setdefault(f.get(b"conn", bytes(4)), []).append(t + struct.pack("<I", len(body)))
        elif op != b"\x07":
            continue
        body += inner[s:e]
    # Block size 1 (100k): a cheaper decompressor state per execution than real bags' 9.
    data = {b"bz2": lambda: bz2.compress(body, 1), b"lz4": lambda: lz4_frame(body)}.get(
        comp, lambda: body)()
    chunk = record([(b"op", b"\x05"), (b"compression", comp), (b"size", struct.pack("<I", len(body)))], data)
    for conn, entries in index.items():
        chunk += record([(b"op", b"\x04"), (b"ver", struct.pack("<I", 1)), (b"conn", conn),
                         (b"count", struct.pack("<I", len(entries)))], b"".join(entries))
    pad = hdr[4]
    hlen = len(record([(b"op", b"\x03"), (b"index_pos", bytes(8)), (b"conn_count", bytes(4)),
                       (b"chunk_count", bytes(4))], pad))
    chunk_pos = len(MAGIC) + hlen
    new_hdr = record([(b"op", b"\x03"), (b"index_pos", struct.pack("<Q", chunk_pos + len(chunk))),
                      (b"conn_count", struct.pack("<I", len(conns))),
                      (b"chunk_count", struct.pack("<I", 1))], pad)
    tail = b"".join(b[c[0] : c[1]] for c in conns)
    tail += record([(b"op", b"\x06"), (b"ver", struct.pack("<I", 1)),
                    (b"chunk_pos", struct.pack("<Q", chunk_pos)),
                    (b"start_time", t_lo or bytes(8)), (b"end_time", t_hi or bytes(8)),
                    (b"count", struct.pack("<I", len(index)))],
                   b"".join(c + struct.pack("<I", len(e)) for c, e in index.items()))
    return MAGIC + new_hdr + chunk + tail


def unindexed(b):
    """The same bag with index_pos = 0, as an unfinished recording has it: forces a scan."""
    _, hdr, _, _, _ = bag_parts(b)
    if not hdr:
        return None
    h = set_field(hdr[2], b"index_pos", bytes(8))
    return b[: hdr[0] + 4] + h + b[hdr[0] + 4 + len(h) :]


def flip(b, at):
    at = min(max(at, 0), len(b) - 1)
    return b[:at] + bytes([b[at] ^ 0x5A]) + b[at + 1 :]


def bag_connections_and_messages(b):
    """(connection fields by id, [(conn id, payload)]) from top-level and bz2/none chunks."""
    conns, msgs = {}, []
    def walk(buf, start):
        for _, _, _, h, d in records(buf, start):
            op = h.get(b"op")
            if op == b"\x07" and b"conn" in h:
                conns.setdefault(struct.unpack("<I", h[b"conn"])[0], fields(d))
            elif op == b"\x02" and b"conn" in h:
                msgs.append((struct.unpack("<I", h[b"conn"])[0], d))
            elif op == b"\x05":
                inner = chunk_payload(h, d)
                if inner is not None:
                    walk(inner, 0)
    walk(b, len(MAGIC))
    return conns, msgs


bags = sorted(os.path.join(root, "fixtures/ros1", f) for f in os.listdir(os.path.join(root, "fixtures/ros1"))
              if f.endswith(".bag"))
per_type = {}
for path in bags:
    b = open(path, "rb").read()
    stem = os.path.basename(path)[:-4]
    if len(b) < LIMIT:
        put("ros1bag", stem, b)
        for frac in (0.3, 0.6, 0.95):
            put("ros1bag", f"{stem}-cut{int(frac * 100)}", b[: int(len(b) * frac)])
        if unindexed(b):
            put("ros1bag", f"{stem}-unindexed", unindexed(b))
    # Small whole bags fuzz fastest: a few messages per chunk, each compression.
    for keep in (3, 12):
        for comp in (None, b"none", b"bz2", b"lz4"):
            small = small_indexed_bag(b, keep, comp)
            if not small:
                continue
            tag = f"{stem}-small{keep}-{(comp or b'same').decode()}"
            put("ros1bag", tag, small)
            if keep == 12 and comp is None:
                put("ros1bag", f"{tag}-cut", small[: len(small) * 2 // 3])
                put("ros1bag", f"{tag}-flip", flip(small, len(small) - 200))
                put("ros1bag", f"{tag}-unindexed", unindexed(small))
    conns, msgs = bag_connections_and_messages(b)
    for c in conns.values():
        t, d = c.get(b"type", b"").decode(errors="replace"), c.get(b"message_definition", b"")
        put("msg_definition", f"bag-{stem}", t.encode() + b"\n" + d)
    for cid, payload in msgs:
        t = conns.get(cid, {}).get(b"type", b"").decode(errors="replace")
        sel = selector(t, False)
        if sel is None or len(payload) > 64 << 10:
            continue
        n = per_type.get(t, 0)
        if n < 8:  # a few per type: the rest add nothing but startup time
            per_type[t] = n + 1
            put("msg_decode", f"bag-{stem}", sel + payload)

# ---------------------------------------------------------------- messages.json cases

peer = os.path.join(root, "crates/ugv-formats/tests/peer_msgs/messages.json")
if os.path.exists(peer):
    for case in json.load(open(peer))["cases"]:
        fmt = case.get("definition_format", "")
        put("msg_definition", f"peer-{fmt}", case["msg_type"] + "\n" + case.get("definition", ""))
        sel = selector(case["msg_type"], case["encoding"] != "ros1")
        if sel is not None:
            put("msg_decode", "peer", sel + bytes.fromhex(case["data_hex"]))

# ROS2-only syntax the fixtures do not carry: defaults, bounds, constants, comments.
for i, text in enumerate([
    "pkg/A\nint32 X=3\nstring NAME=\"hi\" # c\nint32 a 5\nfloat64[] b [1.0, 2.5]\nstring<=8 s \"ok\"\n"
    "uint8[<=4] c\nstring<=5[<=3] d\nB e\n====\nMSG: pkg/B\nbool f\nwstring g\n",
    "pkg/msg/C\n# only comments\n\n",
    "pkg/D\nbuiltin_interfaces/Time t\nbuiltin_interfaces/Duration u\nstd_msgs/Header h\n",
    "pkg/E\nHeader header\ntime t\nduration d\nchar c\nbyte b\n====\nMSG: std_msgs/Header\n"
    "uint32 seq\ntime stamp\nstring frame_id\n",
]):
    put("msg_definition", f"hand{i}", text)
# Each level holds the next twice: the shape that made TypedKind::of's layout exponential.
put("msg_definition", "doubling", "sensor_msgs/Imu\np/T0 a\n" + "".join(
    f"{'=' * 80}\nMSG: p/T{i}\np/T{i + 1} x\np/T{i + 1} y\n" for i in range(40))
    + f"{'=' * 80}\nMSG: p/T40\nuint8 z\n")

# ---------------------------------------------------------------- pcap

def pcap_records(b):
    le = b[:4] in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1")
    e = "<" if le else ">"
    p, recs = 24, []
    while p + 16 <= len(b):
        sec, frac, incl, orig = struct.unpack_from(e + "IIII", b, p)
        if p + 16 + incl > len(b):
            break
        recs.append((sec, frac, orig, b[p + 16 : p + 16 + incl]))
        p += 16 + incl
    return e, b[:24], recs


def pcap_from(e, magic_nanos, link, recs):
    magic = 0xA1B23C4D if magic_nanos else 0xA1B2C3D4
    out = struct.pack(e + "IHHiIII", magic, 2, 4, 0, 0, 65535, link)
    for sec, frac, orig, data in recs:
        out += struct.pack(e + "IIII", sec, frac, len(data), orig) + data
    return out


def pcapng_from(link, recs, tsresol=6):
    def block(t, body):
        body += bytes(-len(body) % 4)
        n = len(body) + 12
        return struct.pack("<II", t, n) + body + struct.pack("<I", n)
    shb = block(0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    opts = struct.pack("<HHB3x", 9, 1, tsresol) + struct.pack("<HH", 0, 0)
    idb = block(1, struct.pack("<HHI", link, 0, 0) + opts)
    epbs = b""
    for sec, frac, orig, data in recs:
        ts = sec * 10**tsresol + frac
        epbs += block(6, struct.pack("<IIIII", 0, ts >> 32, ts & 0xFFFFFFFF, len(data), orig) + data)
    spb = block(3, struct.pack("<I", len(recs[0][3])) + recs[0][3]) if recs else b""
    return shb + idb + epbs + spb


pdir = os.path.join(root, "fixtures/pcap")
for f in sorted(os.listdir(pdir)):
    if not f.endswith(".pcap"):
        continue
    b = open(os.path.join(pdir, f), "rb").read()
    stem = f[:-5]
    if len(b) < LIMIT:
        put("pcap", stem, b)
    e, hdr, recs = pcap_records(b)
    link = struct.unpack_from(e + "I", hdr, 20)[0]
    nanos = hdr[:4] in (b"\x4d\x3c\xb2\xa1", b"\xa1\xb2\x3c\x4d")
    put("pcap", f"{stem}-head3", pcap_from(e, nanos, link, recs[:3]))
    put("pcap", f"{stem}-head20", pcap_from(e, nanos, link, recs[:20]))
    put("pcap", f"{stem}-be", pcap_from(">", nanos, link, recs[:10]))
    ns = [(s, fr * 1000 if not nanos else fr, o, d) for s, fr, o, d in recs[:10]]
    put("pcap", f"{stem}-nanos", pcap_from("<", True, link, ns))
    put("pcap", f"{stem}-pcapng", pcapng_from(link, recs[:10]))
    put("pcap", f"{stem}-pcapng-ns", pcapng_from(link, ns, tsresol=9))
    put("pcap", f"{stem}-cut", b[: len(b) // 3 + 7])
PY

for t in ros1bag pcap msg_definition msg_decode; do
    printf '%-15s %5d files %8d KiB\n' "$t" "$(ls "$here/corpus/$t" | wc -l)" "$(du -sk "$here/corpus/$t" | cut -f1)"
done

# trajfile: small hand-written TUM and KITTI files (headers, separators, a bad line).
mkdir -p "$here/corpus/trajfile"
printf '# timestamp tx ty tz qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 0.1 0 0 0 0 0.05 0.9987\n' > "$here/corpus/trajfile/seed-tum"
printf '1,2,3,4,0,0,0,1\n2\t2\t3\t4\t0\t0\t0\t1\n3 2 3 nan 0 0 0 1\n' > "$here/corpus/trajfile/seed-tum-mixed"
printf '1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 1.5 0 1 0 0 0 0 1 0\n' > "$here/corpus/trajfile/seed-kitti"
