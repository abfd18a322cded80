#!/usr/bin/env bash
# Byte-identity check between two ugvdata binaries (e.g. before and after a refactor): runs the
# demo (fixed seed) and every stage on a peer-written drive (make_drive.py, point clouds and a
# pcap included) with each binary, then compares the sha256 of every output file.
#
# Usage: bench/identity.sh BIN_BEFORE BIN_AFTER [WORK=/tmp/ugvdata-identity] [EXCLUDE_REGEX]
# EXCLUDE_REGEX names output files allowed to differ (say why in the commit), e.g. '\.(png|svg)$'.
# Exit 0 when every compared file is identical, 1 otherwise (the differing files are listed).
# Needs ../shared/peers and a venv with its requirements in $PEERS_PY
# (default: $HOME/.cache/ugvdata-venv/bin/python).
set -euo pipefail
A=$(realpath "$1")
B=$(realpath "$2")
WORK=${3:-/tmp/ugvdata-identity}
EXCLUDE=${4:-'^$'}
HERE="$(cd "$(dirname "$0")/.." && pwd)"
PY=${PEERS_PY:-$HOME/.cache/ugvdata-venv/bin/python}
K="$HERE/../shared/peers"
mkdir -p "$WORK"
D="$WORK/peer-drive"
if [ ! -f "$D/drive.bag" ]; then
  echo "== generating a 20 s peer drive with point clouds (make_drive.py)"
  "$PY" "$K/make_drive.py" --seconds 20 --seed 7 --containers ros1,pcap --no-hash --out-dir "$D" --force > /dev/null
fi

# Both binaries write under the same path (outputs record absolute paths), moved aside after.
run_all() { # BIN DEST
  local bin=$1 out="$WORK/out"
  rm -rf "$out" "$2"
  mkdir -p "$out"
  "$bin" demo --seed 42 --seconds 12 --out "$out/demo" > /dev/null
  # demo.json records each step's wall time; those are replaced by 0 before comparing.
  python3 - "$out/demo/demo.json" <<'PYEOF'
import json, sys
p = sys.argv[1]; d = json.load(open(p))
def z(v):
    if isinstance(v, dict): return {k: (0 if k == "seconds" else z(x)) for k, x in v.items()}
    if isinstance(v, list): return [z(x) for x in v]
    return v
open(p, "w").write(json.dumps(z(d), indent=1))
PYEOF
  "$bin" ingest "$D/drive.bag" "$D/velodyne.pcap" --pipeline "$HERE/pipelines/corridor-steering.toml" --out "$out/store" > /dev/null
  "$bin" build-dataset --pipeline "$HERE/pipelines/corridor-steering.toml" --drives "$out/store" --out "$out/dataset" --threads 2 > /dev/null
  "$bin" build-dataset --pipeline "$HERE/pipelines/corridor-steering.toml" --drives "$out/store" --out "$out/dataset-wds" --format webdataset --threads 1 > /dev/null
  "$bin" release --dataset "$out/dataset" --version 1.0.0 --license CC-BY-4.0 --out "$out/releases" > /dev/null
  "$bin" verify "$out/releases/"* > "$out/verify.txt"
  "$bin" lidar "$D/velodyne.pcap" --out "$out/lidar" > /dev/null
  # Wall-clock timings are the one thing allowed to vary run to run.
  "$bin" evaluate-odometry --est "$D/wheel.tum" --ref "$D/gt.tum" --json |
    python3 -c 'import json,sys; d=json.load(sys.stdin); d.pop("timing_s"); print(json.dumps(d, indent=1))' > "$out/rpe.json"
  "$bin" info "$D/drive.bag" --json > "$out/info.json"
  mv "$out" "$2"
}

echo "== before: $A"
run_all "$A" "$WORK/before"
echo "== after:  $B"
run_all "$B" "$WORK/after"

sums() { (cd "$1" && find . -type f | LC_ALL=C sort | grep -Ev "$EXCLUDE" | xargs sha256sum); }
sums "$WORK/before" > "$WORK/before.sha256"
sums "$WORK/after" > "$WORK/after.sha256"
n=$(wc -l < "$WORK/before.sha256")
if diff "$WORK/before.sha256" "$WORK/after.sha256" > "$WORK/diff.txt"; then
  echo "identical: $n files ($(du -sh "$WORK/after" | cut -f1))"
else
  echo "DIFFERENT (of $n files):"
  cat "$WORK/diff.txt"
  exit 1
fi
