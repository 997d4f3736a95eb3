#!/usr/bin/env bash
# Builds the page into web/dist/ from a clean checkout: `bash web/build.sh`, then serve it with
# `python3 -m http.server -d web/dist` (no bundler) and open http://localhost:8000/.
# - The wasm32 toolchain: rustup's wasm32 target, else Debian's rustc-web (web/cargo-wasm; its
#   --install sets it up with apt).
# - wasm-bindgen-cli at the version Cargo.toml pins (the CLI and the crate must match), built
#   from the registry into cargo's bin folder when missing.
set -euo pipefail
web="$(cd "$(dirname "$0")" && pwd)"
cd "$web"
version=$(sed -n 's/^wasm-bindgen = "=\([0-9.]*\)".*/\1/p' Cargo.toml)
if [ -z "$version" ]; then
  echo 'web/build.sh: web/Cargo.toml must pin wasm-bindgen exactly (wasm-bindgen = "=X.Y.Z")' >&2
  exit 1
fi
bindgen="${CARGO_HOME:-$HOME/.cargo}/bin/wasm-bindgen"
if [ "$("$bindgen" --version 2>/dev/null)" != "wasm-bindgen $version" ]; then
  echo "web/build.sh: installing wasm-bindgen-cli $version" >&2
  # --force: cargo may list it as installed while its binary is gone. Only the wasm-bindgen
  # program, without the test runner's TLS (its default feature), and unoptimised: it writes
  # the same files in 1.3 s instead of 0.4, and builds in 56 s on 2 cores instead of 132.
  CARGO_PROFILE_RELEASE_OPT_LEVEL=0 CARGO_PROFILE_RELEASE_DEBUG=0 \
    cargo install -q --force wasm-bindgen-cli --version "$version" --no-default-features \
    --bin wasm-bindgen
fi
# CARGO_TARGET_DIR, where given, keeps the wasm32 build (CI keeps it across clean clones).
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$web/target/wasm}"
bash cargo-wasm build --release --lib
wasm="$CARGO_TARGET_DIR/wasm32-unknown-unknown/release/posefm_web.wasm"
rm -rf dist.new
mkdir -p dist.new
"$bindgen" --target web --no-typescript --out-dir dist.new "$wasm"
cp index.html app.js plot.js style.css dist.new/
rm -rf dist
mv dist.new dist
size=$(stat -c %s dist/posefm_web_bg.wasm)
gz=$(gzip -9 -c dist/posefm_web_bg.wasm | wc -c)
echo "web/dist: posefm_web_bg.wasm $size bytes ($gz gzipped)"
