#!/usr/bin/env bash
# Cross-build `flightd` for aarch64 Linux (Raspberry Pi 5, Jetson) and check it under qemu.
#
#   bash scripts/arm64.sh               # install (apt, idempotent), cross-build, emulated checks
#   bash scripts/arm64.sh --build-only  # install + cross-build only
#   bash scripts/arm64.sh --unit-tests  # install, then the inference kernels' unit tests
#                                       # (gemm, direct_conv, winograd: NEON against the portable
#                                       # loop and the f64 references) cross-built, run under qemu
#
# Route (Debian 12): rustup cannot fetch targets here, so Debian's `rustc-web` (a rustc with
# the aarch64 target built in) and `libstd-rust-web-dev:arm64` (its aarch64 standard library)
# compile, `gcc-aarch64-linux-gnu` links (and builds the C/assembly of tract-linalg), and
# `qemu-user` runs the result with `qemu-aarch64 -cpu cortex-a76 -L /usr/aarch64-linux-gnu -E
# LD_LIBRARY_PATH=/usr/aarch64-linux-gnu/lib`. The -E matters: libstd-rust-web-dev:arm64 pulls in
# the multiarch libc6:arm64, so the host's /etc/ld.so.cache lists /lib/aarch64-linux-gnu/libc.so.6;
# the sysroot's loader (libc6-arm64-cross) would then load that libc, a different glibc build
# (Debian 12: ld.so 2.36-8cross1, libc 2.36-9+deb12u15), and the first pthread_create spins
# forever (flightd hangs right after "models checked", when it starts its first thread).
#
# Output: target/aarch64/aarch64-unknown-linux-gnu/release/flightd (a separate target dir:
# another rustc than the x86 build's, so the two never invalidate each other).
#
# Checks (each prints one line, the script exits 1 if any fails):
#   (a) `flightd verify-model` on every shipped model in onnx-models/, under qemu, on tract and
#       again with FLIGHTD_BACKEND=arena (the default backend, on its NEON kernels);
#   (b) the same actions: both builds' Q-values lie within verify-model's max |diff| of the
#       exporter's reference, and on every reference vector the best Q leads the second by more
#       than the two diffs together, so both pick the reference's action; then a planner
#       rollout (raw argmax per step) on a fixed map, compared step by step;
#   (c) one short lockstep SITL flight of the arm64 flightd (default arena backend) against the
#       x86 `sitl` (hil-tests/test_arm64_flight.py; a few minutes: ~28 s per encoder run under
#       qemu).
# The x86 flightd and sitl are the ones in target/release, built only if missing.
#
# Environment: JOBS (cargo -j, default 1: the build machine is shared), NICE (default 19).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
TARGET=aarch64-unknown-linux-gnu
TARGET_DIR=$ROOT/target/aarch64
ARM_BIN=$TARGET_DIR/$TARGET/release/flightd
JOBS=${JOBS:-1}
NICE=${NICE:-19}
SYSROOT=/usr/aarch64-linux-gnu
# The loader and the libraries from the same glibc build (see the header); the Pi 5's core
# (ARMv8.2, no SVE): qemu's default `max` CPU also emulates 512-bit SVE and ran verify-model of
# the encoder 1.7x slower (29.1 s against 17.2 s).
QEMU=(qemu-aarch64 -cpu cortex-a76 -L "$SYSROOT" -E "LD_LIBRARY_PATH=$SYSROOT/lib")
start=$(date +%s)

log() { printf '[arm64] %s\n' "$*" >&2; }

install_tools() {
  local need=()
  dpkg --print-foreign-architectures | grep -qx arm64 || {
    log "dpkg --add-architecture arm64"
    dpkg --add-architecture arm64
    apt-get update -qq
  }
  for p in rustc-web libstd-rust-web-dev libstd-rust-web-dev:arm64 gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || need+=("$p")
  done
  if ((${#need[@]})); then
    log "apt-get install ${need[*]}"
    # A fresh machine may hold no arm64 package lists yet.
    apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null 2>&1 || {
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
    }
  fi
  # rustc-web and the arm64 standard library must be the same version, or rustc refuses it.
  local host arm
  host=$(dpkg-query -W -f='${Version}' rustc-web)
  arm=$(dpkg-query -W -f='${Version}' libstd-rust-web-dev:arm64)
  [[ "$host" == "$arm" ]] || { log "rustc-web $host but libstd-rust-web-dev:arm64 $arm: apt-get install both at one version"; exit 1; }
  log "$(/usr/bin/rustc --version) with the $TARGET std, $(aarch64-linux-gnu-gcc --version | head -1), $(qemu-aarch64 --version | head -1)"
}

cross_build() {
  log "cross-building flightd -> $ARM_BIN (log: stderr)"
  RUSTC=/usr/bin/rustc \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
  CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc \
  AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="${QEMU[*]}" \
    nice -n "$NICE" cargo build --release -j "$JOBS" -p firmware-runtime --bin flightd \
      --target "$TARGET" --target-dir "$TARGET_DIR"
  # ELF e_machine (2 bytes at offset 18) is 0xb7 for aarch64.
  [[ "$(od -An -tx2 -j18 -N2 "$ARM_BIN" | tr -d ' ')" == 00b7 ]] || { log "$ARM_BIN is not an aarch64 executable"; exit 1; }
}

unit_tests() {
  log "cross-building the inference unit tests, running them under qemu (-cpu cortex-a76)"
  RUSTC=/usr/bin/rustc \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
  CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc \
  AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar \
  CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="${QEMU[*]}" \
    nice -n "$NICE" cargo test --release -j "$JOBS" -p firmware-runtime --lib \
      --target "$TARGET" --target-dir "$TARGET_DIR" -- inference::
}

install_tools
if [[ "${1:-}" == "--unit-tests" ]]; then
  unit_tests
  log "unit tests done in $(( $(date +%s) - start )) s"
  exit 0
fi
cross_build
log "installed and built in $(( $(date +%s) - start )) s"
[[ "${1:-}" == "--build-only" ]] && exit 0

# ---- emulated checks ------------------------------------------------------------------------
X86_BIN=$ROOT/target/release/flightd
CHECKS=$ROOT/target/arm64-checks
rm -rf "$CHECKS" && mkdir -p "$CHECKS"
failed=0
pass() { printf 'PASS %s\n' "$*"; }
fail() { printf 'FAIL %s\n' "$*"; failed=1; }

# The x86 release binaries (flightd for (b), sitl for (c)) are used as they are when present
# (scripts/setup.sh builds them); only a missing one is built, so this script never rebuilds a
# tree someone else is building.
X86_SITL=$ROOT/target/release/sitl
if [[ -x "$X86_BIN" && -x "$X86_SITL" ]]; then
  log "x86 binaries as found: $(ls -l --time-style=+%F.%T "$X86_BIN" "$X86_SITL" | awk '{print $7, $6}' | tr '\n' ' ')"
else
  log "building the missing x86 binaries (flightd, sitl) for the comparisons and the flight"
  nice -n "$NICE" cargo build --release -j "$JOBS" -p firmware-runtime --bin flightd -p sitl --bin sitl >&2
fi

# (a) verify-model on every shipped model, under qemu (and on x86, for (b)).
for model in onnx-models/*.onnx; do
  name=$(basename "$model" .onnx)
  t0=$(date +%s%N)
  if "${QEMU[@]}" "$ARM_BIN" verify-model "$model" >"$CHECKS/$name.arm64.txt" 2>"$CHECKS/$name.arm64.err"; then
    pass "(a) arm64 verify-model $model in $(( ($(date +%s%N) - t0) / 1000000 )) ms under qemu: $(tr '\n' ';' <"$CHECKS/$name.arm64.txt")"
  else
    fail "(a) arm64 verify-model $model: $(tail -3 "$CHECKS/$name.arm64.err" | tr '\n' ' ')"
  fi
  t0=$(date +%s%N)
  if FLIGHTD_BACKEND=arena "${QEMU[@]}" "$ARM_BIN" verify-model "$model" >"$CHECKS/$name.arm64-arena.txt" 2>"$CHECKS/$name.arm64-arena.err"; then
    pass "(a) arm64 verify-model $model with FLIGHTD_BACKEND=arena in $(( ($(date +%s%N) - t0) / 1000000 )) ms under qemu: $(tr '\n' ';' <"$CHECKS/$name.arm64-arena.txt")"
  else
    fail "(a) arm64 verify-model $model with FLIGHTD_BACKEND=arena: $(tail -3 "$CHECKS/$name.arm64-arena.err" | tr '\n' ' ')"
  fi
  "$X86_BIN" verify-model "$model" >"$CHECKS/$name.x86.txt" 2>"$CHECKS/$name.x86.err" || fail "(a) x86 verify-model $model: $(tail -3 "$CHECKS/$name.x86.err" | tr '\n' ' ')"
done

# (b) The same actions. Both builds are within max|diff| of the exporter's reference Q-values
# (verify-model's report); where every reference vector's best Q leads its second by more than
# the two diffs together, both builds pick the reference's action. Then the planner's whole
# rollout (one argmax per step, no known-map rules) on a fixed map, compared waypoint by waypoint.
python3 - "$CHECKS" onnx-models <<'PY' || failed=1
import ast, re, struct, sys
from pathlib import Path
checks, models = Path(sys.argv[1]), Path(sys.argv[2])
def npy(path):
    b = path.read_bytes()
    n = struct.unpack("<H", b[8:10])[0]
    h = ast.literal_eval(b[10:10 + n].decode())
    assert h["descr"] == "<f4" and not h["fortran_order"], h
    vals = struct.unpack(f"<{len(b[10 + n:]) // 4}f", b[10 + n:])
    return h["shape"], vals
def diffs(txt):
    return {m.group(1): float(m.group(2)) for m in re.finditer(r": (\w+) ok \(\d+ values, max \|diff\| ([0-9.e+-]+)", txt)}
bad = 0
for ref in sorted(models.glob("*.ref/output_q.npy")):
    name = ref.parent.name[:-4]
    shape, q = npy(ref)
    width = shape[-1]
    d_arm = diffs((checks / f"{name}.arm64.txt").read_text()).get("q")
    d_x86 = diffs((checks / f"{name}.x86.txt").read_text()).get("q")
    if d_arm is None or d_x86 is None:
        print(f"FAIL (b) {name}: no q diff in verify-model output (arm64 {d_arm}, x86 {d_x86})"); bad = 1; continue
    for row in range(len(q) // width):
        v = q[row * width:(row + 1) * width]
        order = sorted(range(width), key=lambda i: -v[i])
        gap = v[order[0]] - v[order[1]]
        ok = gap > d_arm + d_x86
        verdict = f"both pick {order[0]}" if ok else f"cannot tell: lead <= the two diffs ({d_arm + d_x86:.3e})"
        print(f"{'PASS' if ok else 'FAIL'} (b) {name} vector {row}: reference action {order[0]}, best Q leads the next by {gap:.3e}; "
              f"|Q - ref| arm64 {d_arm:.2e}, x86 {d_x86:.2e}: {verdict}")
        bad |= not ok
sys.exit(bad)
PY
cat >"$CHECKS/plan.json" <<'JSON'
{"half_extent_m": 30.0, "spawn": {"north_m": -20.0, "east_m": -20.0, "yaw_rad": 0.0}, "goal_ned_m": [20.0, 20.0],
 "obstacles": [
  {"kind": "box", "known": true, "footprint": {"shape": "rect", "x": 0.0, "y": 0.0, "hx": 6.0, "hy": 3.0, "yaw": 0.5}, "bottom_m": 0.0, "top_m": 10.0, "colour": [120, 120, 120], "texture": "plain"},
  {"kind": "pole", "known": true, "footprint": {"shape": "circle", "x": -8.0, "y": 10.0, "r": 2.0}, "bottom_m": 0.0, "top_m": 10.0, "colour": [200, 60, 60], "texture": "plain"}]}
JSON
plan_args=(plan --scenario "$CHECKS/plan.json" --model onnx-models/planner.onnx --rules none --max-steps 60)
if "${QEMU[@]}" "$ARM_BIN" "${plan_args[@]}" --png "$CHECKS/plan-arm64.png" >"$CHECKS/plan.arm64.json" 2>"$CHECKS/plan.arm64.err" \
   && "$X86_BIN" "${plan_args[@]}" --png "$CHECKS/plan-x86.png" >"$CHECKS/plan.x86.json" 2>"$CHECKS/plan.x86.err"; then
  # The rollout's decisions (grid waypoints, headings, outcome), not its timings or paths.
  if summary=$(python3 - "$CHECKS/plan.arm64.json" "$CHECKS/plan.x86.json" <<'PY'
import json, sys
keys = ("outcome", "steps", "waypoints_px", "headings")
arm, x86 = ({k: json.load(open(p)).get(k) for k in keys} for p in sys.argv[1:3])
print(f"{x86['outcome']} in {x86['steps']} steps, headings {x86['headings']}")
sys.exit(arm != x86 or x86["headings"] is None)
PY
  ); then
    pass "(b) planner rollout (raw argmax, no rules): arm64 and x86 take the same steps: $summary"
  else
    fail "(b) planner rollout differs: compare $CHECKS/plan.arm64.json $CHECKS/plan.x86.json"
  fi
else
  fail "(b) flightd plan failed: $(tail -2 "$CHECKS/plan.arm64.err" "$CHECKS/plan.x86.err" 2>/dev/null | tr '\n' ' ')"
fi

# (c) one lockstep SITL flight of the arm64 flightd against the x86 sitl.
PY=${PYTHON:-$ROOT/.venv/bin/python}
if [[ -x "$PY" ]]; then
  t0=$(date +%s)
  if "$PY" -m pytest -q -rs hil-tests/test_arm64_flight.py -s -o tmp_path_retention_policy=failed >"$CHECKS/flight.txt" 2>&1; then
    pass "(c) lockstep SITL flight ($(( $(date +%s) - t0 )) s with pytest): $(grep -m1 'arm64 under qemu' "$CHECKS/flight.txt" || tail -1 "$CHECKS/flight.txt")"
  else
    fail "(c) lockstep SITL flight: $(tail -5 "$CHECKS/flight.txt" | tr '\n' ' ')"
  fi
  # pytest's own summary ("1 skipped in 0.1s"), not the test's "N skipped:" decision count.
  grep -qE '[0-9]+ skipped( in |,)' "$CHECKS/flight.txt" && fail "(c) the flight was skipped: $(grep -m1 SKIPPED "$CHECKS/flight.txt")"
else
  fail "(c) no Python at $PY with pytest + pymavlink (bash scripts/setup.sh makes .venv; or set PYTHON)"
fi

log "checks done in $(( $(date +%s) - start )) s (outputs in $CHECKS)"
exit "$failed"
