#!/usr/bin/env bash
# Daemon / bare-loop cost ratio in instructions (valgrind), immune to machine load.
# Differences a 600 s and a 200 s slice so that start-up cancels out; the hash seed is
# fixed so that two runs of one commit count alike. Needs valgrind; about 4 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
py=$(python3 -c 'import sys; print(sys.executable)')
export PYTHONHASHSEED=0
count() {
  valgrind --tool=cachegrind --cache-sim=no --cachegrind-out-file=/dev/null \
    "$py" bench/slice.py "$1" "$2" 2>&1 | awk '/I *refs/ {gsub(",", "", $4); print $4}'
}
d=$(( $(count daemon 600) - $(count daemon 200) ))
b=$(( $(count bare 600) - $(count bare 200) ))
echo "instructions per 400 simulated s: daemon $d, bare loop $b"
python3 -c "print(f'per simulated second: daemon {$d / 400e6:.3f} M, bare loop {$b / 400e6:.3f} M; ratio {$d / $b:.2f}')"
