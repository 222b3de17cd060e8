#!/usr/bin/env bash
# Issue 31's control-loop benchmark (not part of CI): starts the release server, measures four
# sessions stepping at 50 Hz over WebSocket alone (the baseline), then while each attack of
# examples/attacks.rs runs from a second process, and prints each run's round-trip p99 and its
# ratio to the baseline's. The attacking client runs at the lowest priority (nice 19): on one
# machine it stands in for a client elsewhere, so that what slows the control loops is the
# server's work for it, not the attacking program's own CPU time. A baseline is measured right
# before each attack (alternating, so that the host's drift falls on both alike); each attack's
# ratio is to the baseline beside it and to the median of all baselines.
#
#   bash scripts/attacks.sh [SECONDS] [ATTACK ...]
#   ATTACK: state csv tracks same-session big-plan creations slow-clients (default: all)
#   SERVER=path/to/armplan measures another build of the server (another revision's, say)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-10}"
shift || true
attacks=("$@")
if [ ${#attacks[@]} -eq 0 ]; then
  attacks=(state csv tracks same-session big-plan creations slow-clients)
fi
port="${PORT:-18182}"
cargo build --release --quiet --bin armplan --example attacks
log="$(mktemp)"
"${SERVER:-./target/release/armplan}" serve --addr "127.0.0.1:$port" 2>"$log" &
server=$!
out="$(mktemp)"
trap 'kill $server 2>/dev/null || true; rm -f "$log" "$out"' EXIT
for _ in $(seq 100); do
  curl -sf "http://127.0.0.1:$port/healthz" >/dev/null 2>&1 && break
  sleep 0.1
done
bin=./target/release/examples/attacks
p99() { awk '/^control loops/ { for (i = 1; i <= NF; i++) if ($i == "p99") print $(i+1) }'; }
bases=()
results=()
for a in "${attacks[@]}"; do
  base_line="$($bin measure --addr "127.0.0.1:$port" --seconds "$seconds")"
  echo "baseline:      $base_line"
  base="$(echo "$base_line" | p99)"
  bases+=("$base")
  : >"$out"
  nice -n 19 $bin attack "$a" --addr "127.0.0.1:$port" --seconds "$((seconds + 2))" >"$out" 2>&1 &
  attacker=$!
  for _ in $(seq 600); do grep -q '^ready' "$out" && break; sleep 0.1; done
  sleep 0.5
  line="$($bin measure --addr "127.0.0.1:$port" --seconds "$seconds")"
  wait $attacker || true
  ratio="$(echo "$line" | p99 | awk -v b="$base" '{ printf "%.2f", $1 / b }')"
  printf '%-14s %s  (p99 %s× the baseline before it)\n' "$a:" "$line" "$ratio"
  grep -v '^ready' "$out" | sed 's/^/               /'
  results+=("$a $(echo "$line" | p99)")
done
median="$(printf '%s\n' "${bases[@]}" | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }')"
echo "median baseline p99: $median ms"
for r in "${results[@]}"; do
  echo "$r" | awk -v m="$median" '{ printf "  %-14s p99 %s ms = %.2f× the median baseline\n", $1 ":", $2, $2 / m }'
done
kill -0 $server && echo "server still up"
if grep -E 'status=5[0-9][0-9]' "$log" | grep -vq 'status=503'; then
  echo "FAIL: the server log shows 5xx other than 503"; exit 1
fi
