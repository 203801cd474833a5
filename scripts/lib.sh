# Shared by scripts/demo and scripts/test: install what is missing, configure and build.
# Everything comes from Debian 12 packages (and npm for the browser test).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD_DIR="${BUILD_DIR:-$ROOT/build}"
JOBS="${JOBS:-$(nproc)}"

BUILD_PACKAGES=(g++ cmake ninja-build pkg-config libboost1.74-dev libeigen3-dev nlohmann-json3-dev libmosquitto-dev
                libspdlog-dev catch2 xz-utils)  # xz: the arena sessions in tests/data are compressed

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi
}

# Installs the Debian packages given that are not installed yet (apt-get update only if needed).
ensure_packages() {
  local missing=()
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "== installing: ${missing[*]}"
    as_root apt-get update -q
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -q --no-install-recommends "${missing[@]}"
  fi
}

# Configures (once) and builds the Release tree into $BUILD_DIR (binaries in $BUILD_DIR/bin).
build_release() {
  if [ ! -f "$BUILD_DIR/build.ninja" ]; then
    cmake -S "$ROOT" -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release
  fi
  cmake --build "$BUILD_DIR" -j "$JOBS" "$@"
}

# The libFuzzer targets (tests/fuzz/fuzz_TARGET.cpp, corpus in tests/fuzz/corpus/TARGET).
FUZZ_TARGETS=(p3 imu ammc messages recording config static)
FUZZ_DIR="$ROOT/build-fuzz"

# Configures (once) and builds the fuzz targets with clang into $FUZZ_DIR.
build_fuzz() {
  ensure_packages "${BUILD_PACKAGES[@]}" clang-14 libclang-rt-14-dev
  if [ ! -f "$FUZZ_DIR/build.ninja" ]; then
    CXX=clang++-14 cmake -S "$ROOT" -B "$FUZZ_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Debug -DRINKNAV_FUZZ=ON -DRINKNAV_TESTS=OFF
  fi
  cmake --build "$FUZZ_DIR" -j "$JOBS"
}
