#!/usr/bin/env bash
# The main job: a SITL flight on a default scenario (forest, evaluation seed 1000000) with the
# flight runtime in the loop, in real time. Writes results/demo/: the autopilot's flight log,
# summary.json and trajectory.png, and flightd's latency report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out=results/demo
mkdir -p "$out"
models=onnx-models
if [ ! -f "$models/encoder.onnx" ] || [ ! -f "$models/avoid_policy.onnx" ]; then
  models=target/demo-models
  echo "demo: NOTE no trained models are shipped in onnx-models/ yet; flying seeded UNTRAINED"
  echo "      Table 2/3 models from '$models' (the runtime works; the policy does not avoid)."
  .venv/bin/python -m train export --init random --seed 0 --out "$models" > /dev/null
fi
cat > "$out/flightd.toml" <<TOML
[models]
dir = "$PWD/$models"
[control]
avoid_duration_s = 45.0
end_action = "land"
[telemetry]
latency_json = "$PWD/$out/flightd-latency.json"
TOML
target/release/sitl run --family forest --seed 1000000 --duration 60 --out "$out" > "$out/sitl.log" 2>&1 &
sitl_pid=$!
trap 'kill $sitl_pid $fd_pid 2>/dev/null || true' EXIT
sleep 1
target/release/flightd fly --config "$out/flightd.toml" > "$out/flightd.log" 2>&1 &
fd_pid=$!
wait $sitl_pid || true
kill -INT $fd_pid 2>/dev/null || true
sleep 2
kill $fd_pid 2>/dev/null || true
echo "demo: autopilot summary ($out/summary.json):"
cat "$out/summary.json"
echo "demo: trajectory picture $out/trajectory.png, flight log $out/flight_log.csv, runtime log $out/flightd.log"
