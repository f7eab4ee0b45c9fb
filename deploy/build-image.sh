#!/usr/bin/env bash
# Builds the eha-health Docker image from this checkout without pulling anything: the release binary is built on
# this host (cargo), stripped of its debug information, and copied with the shared libraries `ldd` says it links
# onto the empty base image (`FROM scratch`). The image runs on hosts with the same architecture (x86_64 here).
# The binary embeds the shipped estimator (models/estimator.bin); the build stops if that file does not match this
# checkout's inputs, since the prognostics node would then train at its first start instead of answering at once.
#
#   deploy/build-image.sh                  # release build -> eha-health:latest (or $EHA_IMAGE)
#   deploy/build-image.sh --profile dev    # the dev build `cargo test` already made (CI: no second build of
#                                          # the workspace; the numerical crates are optimised in it too)
set -euo pipefail
cd "$(dirname "$0")/.."
image="${EHA_IMAGE:-eha-health:latest}"
profile=release
case "${1:-}" in
  --profile) profile="${2:?--profile dev|release}" ;;
  "") ;;
  *) echo "build-image: unknown argument $1 (--profile dev|release)" >&2; exit 2 ;;
esac
command -v docker >/dev/null || { echo "build-image: docker is required" >&2; exit 1; }
target="${CARGO_TARGET_DIR:-target}"
case "$profile" in
  release) cargo build --release --locked --workspace --bins; bin="$target/release/eha" ;;
  # The same command line as the tests' build (so the same features): nothing is rebuilt after `cargo test`.
  dev) cargo test --workspace --locked --no-run; bin="$target/debug/eha" ;;
  *) echo "build-image: --profile $profile: dev or release" >&2; exit 2 ;;
esac
"$bin" train --check models/estimator.bin || {
  echo "build-image: models/estimator.bin does not match this checkout (above); retrain it first:" >&2
  echo "  cargo run --release -p eha-cli -- train --out models/estimator.bin" >&2
  exit 1
}
ctx=deploy/.context
rm -rf "$ctx"
mkdir -p "$ctx/rootfs/usr/local/bin" "$ctx/rootfs/tmp" "$ctx/rootfs/etc/eha" "$ctx/writable/data" "$ctx/writable/cache"
chmod 1777 "$ctx/rootfs/tmp"
objcopy --strip-debug "$bin" "$ctx/rootfs/usr/local/bin/eha"
# Every library the binary links, and the dynamic loader, at the paths the binary looks them up.
libs=$(ldd "$bin" | awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// { print $1 }')
[ -n "$libs" ] || { echo "build-image: ldd found no libraries for $bin" >&2; exit 1; }
for lib in $libs; do
  mkdir -p "$ctx/rootfs$(dirname "$lib")"
  cp -L "$lib" "$ctx/rootfs$lib"
done
cp configs/nodes/fleet.toml "$ctx/rootfs/etc/eha/fleet.toml"
cp deploy/Dockerfile "$ctx/Dockerfile"
docker build -t "$image" "$ctx"
echo "built $image from the $profile build ($(du -sh "$ctx/rootfs" | cut -f1) uncompressed)"
