#!/usr/bin/env bash
# Byte-for-byte comparison of two posefm binaries' outputs: a restructuring must not change one
# byte. Runs the same commands with both on the same inputs and seeds: the flow (.flo and PNG)
# and a run of each model with every kernel set, a dataset run with ground truth (metrics.json,
# posegraph.g2o, trajectory.png), a bag run with --odometry-out and a fisheye --calib run.
#
#   benches/compare_outputs.sh OLD_BINARY NEW_BINARY [WORK_DIR]
#
# Prints each file that differs and a count; exits 1 when any file differs or a command fails.
# The outputs of each binary are made once per WORK_DIR: a rerun goes on where it stopped.
# About 10 minutes on lavapipe (2 cores): the gpu kernel set is the slow one there.
set -euo pipefail
old=$(realpath "$1") new=$(realpath "$2")
work=${3:-$(mktemp -d)}
cd "$(dirname "$0")/.."
fix=tests/fixtures
mkdir -p "$work"
# Frames at 212x200, the aspect ratio of the fisheye calibration (848x800): a moving pattern.
fisheye_frames=$work/fisheye-frames
mkdir -p "$fisheye_frames"
python3 - "$fisheye_frames" <<'PY'
import math, struct, sys, zlib
def png(path, w, h, px):
    raw = b"".join(b"\0" + bytes(px(x, y, c) for x in range(w) for c in range(3)) for y in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    open(path, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                           + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
for i in range(3):
    png(f"{sys.argv[1]}/{i:06d}.png", 212, 200,
        lambda x, y, c: int(128 + 60 * math.sin(0.2 * (x + 3 * i) + 0.1 * c * y) + 40 * math.cos(0.13 * y)))
PY

outputs() { # BINARY DIR
  local bin=$1 dir=$2
  mkdir -p "$dir"
  "$bin" synth-weights --seed 7 --out "$dir/posefm.safetensors" -q
  "$bin" synth-weights --seed 7 --variant tartanvo --out "$dir/tartanvo.safetensors" -q
  local w=$dir/posefm.safetensors t=$dir/tartanvo.safetensors
  for set in cpu gpu portable; do
    "$bin" flow -q -w "$w" --img1 tests/data/frame0.png --img2 tests/data/frame1.png \
      --out "$dir/flow-$set.flo" --png "$dir/flow-$set.png" --kernels "$set"
    "$bin" run -q -w "$w" --dataset tum "$fix/datasets/tum/rgbd_dataset_freiburg1_xyz" \
      --frames 0:3 --samples 4 --seed 3 --save-flow --kernels "$set" -o "$dir/tum-posefm-$set"
    "$bin" run -q -w "$t" --dataset tum "$fix/datasets/tum/rgbd_dataset_freiburg1_xyz" \
      --frames 0:2 --kernels "$set" -o "$dir/tum-tartanvo-$set"
  done
  "$bin" run -q -w "$w" --bag "$fix/bags/cameras.mcap" --topic /rgb8/image_raw --samples 3 \
    --odometry-out "$dir/bag-odometry.mcap" -o "$dir/bag"
  "$bin" run -q -w "$w" --images "$fisheye_frames" --calib "$fix/calib/opencv4_fisheye.xml" \
    --samples 3 --seed 1 -o "$dir/fisheye"
  "$bin" run -q -w "$w" --images "$fisheye_frames" --calib "$fix/calib/opencv4_fisheye.xml" \
    --undistort-fov 90 --samples 3 --seed 1 -o "$dir/fisheye-fov"
  "$bin" eval --ref "$fix/datasets/tum/rgbd_dataset_freiburg1_xyz/groundtruth.txt" \
    --run "$dir/tum-posefm-cpu" --json --plot "$dir/reliability.png" > "$dir/eval.json"
}

# A binary's outputs are made once per WORK_DIR (a rerun after a failure starts where it was),
# both in the same folder, since outputs may name their paths (eval --plot's title does).
for side in old new; do
  if [ ! -e "$work/$side.complete" ]; then
    rm -rf "$work/outputs"
    outputs "${!side}" "$work/outputs"
    rm -rf "$work/$side" && mv "$work/outputs" "$work/$side" && touch "$work/$side.complete"
  fi
done
# The weights are written by each binary too, so they are compared like every other output.
(cd "$work/old" && find . -type f | sort) > "$work/old.list"
(cd "$work/new" && find . -type f | sort) > "$work/new.list"
if ! cmp -s "$work/old.list" "$work/new.list"; then
  echo "the two binaries wrote different files:"; diff "$work/old.list" "$work/new.list" || true
  exit 1
fi
differ=0
while read -r f; do
  if ! cmp -s "$work/old/$f" "$work/new/$f"; then
    echo "differs: $f"; differ=$((differ + 1))
  fi
done < "$work/old.list"
echo "$(wc -l < "$work/old.list") files compared, $differ differ ($work)"
[ "$differ" -eq 0 ]
