#!/usr/bin/env bash
# Byte-for-byte comparison of two posefm binaries' outputs: a restructuring must not change one
# byte. Runs the same commands with both on the same inputs and seeds: the flow (.flo and PNG)
# and a run of each model with every kernel set, a dataset run with ground truth (metrics.json,
# posegraph.g2o, trajectory.png), a bag run with --odometry-out and a fisheye --calib run.
#
#   benches/compare_outputs.sh OLD_BINARY NEW_BINARY [WORK_DIR]
#
# Prints each file that differs and a count; exits 1 when any file differs or a command fails.
# About 10 minutes on lavapipe (2 cores): the gpu kernel set is the slow one there.
set -euo pipefail
old=$(realpath "$1") new=$(realpath "$2")
work=${3:-$(mktemp -d)}
cd "$(dirname "$0")/.."
fix=tests/fixtures
mkdir -p "$work"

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
  "$bin" run -q -w "$w" --images "$fix/bags/images/rgb" --calib "$fix/calib/opencv4_fisheye.xml" \
    --samples 3 --seed 1 -o "$dir/fisheye"
  "$bin" run -q -w "$w" --images "$fix/bags/images/rgb" --calib "$fix/calib/opencv4_fisheye.xml" \
    --undistort-fov 90 --samples 3 --seed 1 -o "$dir/fisheye-fov"
  "$bin" eval --ref "$fix/datasets/tum/rgbd_dataset_freiburg1_xyz/groundtruth.txt" \
    --run "$dir/tum-posefm-cpu" --json --plot "$dir/reliability.png" > "$dir/eval.json"
}

outputs "$old" "$work/old"
outputs "$new" "$work/new"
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
