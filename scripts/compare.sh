#!/usr/bin/env bash
# Speed guard (not part of CI): builds revision REV beside the working tree's HEAD and measures
# both in one run on this machine, alternating REV and HEAD round by round so that the host's
# drift falls on both alike, then prints each measure's median over the rounds and the ratio
# HEAD ÷ REV (for times: below 1 is faster; for throughputs: above 1 is more).
#
#   bash scripts/compare.sh REV [ROUNDS]        # e.g. bash scripts/compare.sh 2945be4 3
#
# Measures (each round, each build):
#   sds_ms, sds_fcdwa_ms   `armplan run arm-paper --planner P`: median `plan_time_ms` of 9 / 5
#   random_sds_ms          `armplan bench --random-arm 50 --seed 1`: sds's median plan time
#                          (and its success count, which must not change)
#   http_static_rps        `examples/loadgen --concurrency 4 --mix static:1` (5 s): plans/s
#   http_dynamic_rps       the same with `--mix dynamic:1`
#   session_step_us        `examples/loadgen --sessions 20 --hz 50 --ws` (5 s): server step p50
# The load client is HEAD's for both servers. A measure REV's build does not support (an older
# command line, no sessions) is shown as n/a.
#
# COMPARE_DIR (default target/compare) holds REV's worktree and its build; both are reused.
set -euo pipefail
cd "$(dirname "$0")/.."
rev="${1:?usage: bash scripts/compare.sh REV [ROUNDS]}"
rounds="${2:-3}"
sha="$(git rev-parse --short "$rev^{commit}")"
dir="${COMPARE_DIR:-target/compare}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
tree="$dir/$sha-src"
if [ ! -d "$tree" ]; then
  git worktree add --detach "$tree" "$sha" >/dev/null
fi
echo "building $sha (in $tree) and HEAD ..." >&2
(cd "$tree" && CARGO_TARGET_DIR="$dir/$sha-target" cargo build --release --quiet --bin armplan)
cargo build --release --quiet --bin armplan --example loadgen
old="$dir/$sha-target/release/armplan"
new="./target/release/armplan"
loadgen="./target/release/examples/loadgen"
port="${PORT:-18390}"
out="$(mktemp)"
trap 'rm -f "$out"' EXIT

numbers() { echo "$1" | tr ' ' '\n' | { grep -E '^[0-9.]+$' || true; }; }

median() { sort -g | awk '{ v[NR] = $1 } END { if (NR == 0) print "n/a"; else print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }

plan_ms() { # BIN PLANNER RUNS
  for _ in $(seq "$3"); do
    "$1" run arm-paper --planner "$2" --json - 2>/dev/null |
      grep -o '"plan_time_ms": *[0-9.e+-]*' | grep -o '[0-9.e+-]*$' || true
  done | median
}

random_sds() { # BIN -> "median_ms successes" from the first table's sds row
  "$1" bench --random-arm 50 --seed 1 2>/dev/null | awk -F'|' '
    /^\| group/ { for (i = 1; i <= NF; i++) if ($i ~ /plan time ms/) col = i }
    col && $3 ~ /^ sds $/ { split($col, t, " "); split($4, s, "/"); gsub(/ /, "", s[1]); print t[1], s[1]; exit }' || true
}

with_server() { # BIN COMMAND... : runs COMMAND against BIN's server
  local bin="$1"; shift
  "$bin" serve --addr "127.0.0.1:$port" >/dev/null 2>&1 &
  local pid=$!
  for _ in $(seq 100); do
    curl -sf "http://127.0.0.1:$port/healthz" >/dev/null 2>&1 && break
    sleep 0.1
  done
  "$@" || true
  kill "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
}

throughput() { # MIX
  "$loadgen" --addr "127.0.0.1:$port" --concurrency 4 --seconds 5 --mix "$1" 2>/dev/null |
    awk '/^closed loop/ { for (i = 1; i <= NF; i++) if ($i == "req/s;") print $(i - 1) }'
}

step_us() {
  "$loadgen" --addr "127.0.0.1:$port" --sessions 20 --hz 50 --ws --seconds 5 2>/dev/null |
    awk '/server step p50/ { for (i = 1; i <= NF; i++) if ($i == "p50" && $(i - 1) == "step" && $(i - 2) == "server") { v = $(i + 1); gsub(/[^0-9.]/, "", v); print v; exit } }'
}

declare -A samples
measure() { # NAME BIN
  local bin="$2" which="$1"
  samples[sds_ms,$which]+="$(plan_ms "$bin" sds 9) "
  samples[sds_fcdwa_ms,$which]+="$(plan_ms "$bin" sds-fcdwa 5) "
  local ms="" ok=""
  read -r ms ok < <(random_sds "$bin" || true) || true
  samples[random_sds_ms,$which]+="${ms:-n/a} "
  samples[random_sds_success,$which]+="${ok:-n/a} "
  samples[http_static_rps,$which]+="$(with_server "$bin" throughput static:1) "
  samples[http_dynamic_rps,$which]+="$(with_server "$bin" throughput dynamic:1) "
  samples[session_step_us,$which]+="$(with_server "$bin" step_us) "
}

for r in $(seq "$rounds"); do
  echo "round $r of $rounds ..." >&2
  if [ $((r % 2)) -eq 1 ]; then measure old "$old"; measure new "$new"
  else measure new "$new"; measure old "$old"; fi
done

echo "HEAD ($(git rev-parse --short HEAD)) against $sha, $rounds rounds alternating, medians; host: $(nproc) cores, $(uname -r)"
printf '%-20s %12s %12s %8s\n' measure "$sha" HEAD ratio
for m in sds_ms sds_fcdwa_ms random_sds_ms random_sds_success http_static_rps http_dynamic_rps session_step_us; do
  a="$(numbers "${samples[$m,old]}" | median)"
  b="$(numbers "${samples[$m,new]}" | median)"
  ratio="n/a"
  if [ "$a" != n/a ] && [ "$b" != n/a ]; then ratio="$(awk -v a="$a" -v b="$b" 'BEGIN { if (a > 0) printf "%.2f", b / a; else print "n/a" }')"; fi
  printf '%-20s %12s %12s %8s\n' "$m" "$a" "$b" "$ratio"
done
