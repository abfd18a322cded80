#!/usr/bin/env bash
# build-dataset vs the reference Python pipeline (../shared/peers/ref_pipeline.py) on the same
# peer-written drive: samples/s, input MB/s, peak RSS; figures go to docs/performance.md.
#
# Usage: bench/dataset.sh [SECONDS=600] [WORK=/tmp/ugvdata-bench]
# Needs: a release build (cargo build --release), a venv with ../shared/peers/requirements-peers.txt
# in $PEERS_PY (default: $HOME/.cache/ugvdata-venv/bin/python, which has the same pins).
set -euo pipefail
SECS=${1:-600}
WORK=${2:-/tmp/ugvdata-bench}
HERE="$(cd "$(dirname "$0")/.." && pwd)"
PY=${PEERS_PY:-$HOME/.cache/ugvdata-venv/bin/python}
BIN=${UGVDATA_BIN:-${CARGO_TARGET_DIR:-$HERE/target}/release/ugvdata}
K="$HERE/../shared/peers"
mkdir -p "$WORK"
D="$WORK/peer-$SECS"
if [ ! -f "$D/drive.bag" ]; then
  echo "== generating a ${SECS}s peer drive (make_drive.py)"
  "$PY" "$K/make_drive.py" --seconds "$SECS" --seed 1 --containers ros1,pcap --no-points --no-hash --out-dir "$D" --force
fi
BAG_MB=$(python3 -c "import os;print(os.path.getsize('$D/drive.bag')/1e6)")
T=/usr/bin/time
fmt='%e s wall, %U s user, %M KB peak RSS'
recipe="$WORK/steer.toml"
sed 's/^rebalance = "downsample"/rebalance = "none"/' "$HERE/pipelines/corridor-steering.toml" > "$recipe"

echo "== ugvdata ingest ($BAG_MB MB bag)"
rm -rf "$WORK/store-$SECS" "$WORK/ds-$SECS" "$WORK/ref-$SECS"
$T -f "ingest: $fmt" "$BIN" ingest "$D/drive.bag" --pipeline "$recipe" --out "$WORK/store-$SECS" > /dev/null
echo "== ugvdata build-dataset"
$T -f "build-dataset: $fmt" "$BIN" build-dataset --pipeline "$recipe" --drives "$WORK/store-$SECS" --out "$WORK/ds-$SECS" --json > "$WORK/ds-$SECS.json"
echo "== ref_pipeline.py"
$T -f "ref_pipeline: $fmt" "$PY" "$K/ref_pipeline.py" "$D/drive.bag" --out-dir "$WORK/ref-$SECS" > "$WORK/ref-$SECS.json"
python3 - "$WORK/ds-$SECS.json" "$WORK/ref-$SECS/manifest.json" <<'PYEOF'
import json, sys
ours = json.load(open(sys.argv[1])); ref = json.load(open(sys.argv[2]))
print(f"ugvdata samples: {ours['samples']}  ref_pipeline samples: {ref['samples']} in {ref['timing_s']['total']} s ({ref['samples_per_s']} samples/s)")
PYEOF
