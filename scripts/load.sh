#!/usr/bin/env bash
# Load check of `armplan serve` (not part of CI): starts the release server, drives it with
# examples/loadgen.rs at several concurrencies with a mix of valid, invalid, malformed and
# impossible requests, then open-loop at half the peak plan rate, and checks that the server
# never answered 5xx other than 503 and is still up.
#
#   bash scripts/load.sh [SECONDS] [MIX]
#   MIX: kind:weight,... of static,dynamic,invalid,malformed,impossible
#        (default static:6,dynamic:1,invalid:1,malformed:1,impossible:1)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-10}"
mix="${2:-static:6,dynamic:1,invalid:1,malformed:1,impossible:1}"
port="${PORT:-18181}"
cargo build --release --quiet --bin armplan --example loadgen
log="$(mktemp)"
./target/release/armplan serve --addr "127.0.0.1:$port" --queue 256 2>"$log" &
server=$!
trap 'kill $server 2>/dev/null || true; rm -f "$log"' EXIT
for _ in $(seq 50); do
  curl -sf "http://127.0.0.1:$port/healthz" >/dev/null 2>&1 && break
  sleep 0.1
done
gen() { ./target/release/examples/loadgen --addr "127.0.0.1:$port" --seconds "$seconds" --mix "$mix" "$@"; }
peak=0
for c in 1 2 4 8 16 32; do
  out="$(gen --concurrency "$c")"
  echo "$out"
  rate="$(echo "$out" | awk '/^closed loop/ { for (i = 1; i <= NF; i++) if ($i == "req/s;") print $(i-1) }')"
  peak="$(awk -v a="$peak" -v b="$rate" 'BEGIN { print (b > a) ? b : a }')"
done
half="$(awk -v p="$peak" 'BEGIN { printf "%.0f", p / 2 }')"
echo "peak $peak req/s; open loop at half of it:"
gen --rate "$half"
curl -sf "http://127.0.0.1:$port/healthz" >/dev/null && echo "server still up"
if grep -q '" 5[0-9][0-9] ' "$log" && grep -E 'status=5[0-9][0-9]' "$log" | grep -vq 'status=503'; then
  echo "FAIL: the server log shows 5xx other than 503"; exit 1
fi
