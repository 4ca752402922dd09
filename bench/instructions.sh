#!/usr/bin/env bash
# Daemon / bare-loop cost ratio in instructions (callgrind), immune to machine load.
# Differences a 900 s and a 300 s slice so that start-up cancels out. Needs valgrind.
set -euo pipefail
cd "$(dirname "$0")/.."
py=$(python3 -c 'import sys; print(sys.executable)')
count() {
  valgrind --tool=callgrind --callgrind-out-file=/dev/null "$py" bench/slice.py "$1" "$2" 2>&1 \
    | awk '/Collected/ {print $4}'
}
d=$(( $(count daemon 900) - $(count daemon 300) ))
b=$(( $(count bare 900) - $(count bare 300) ))
echo "instructions per 600 simulated s: daemon $d, bare loop $b"
python3 -c "print(f'daemon / bare loop instruction ratio: {$d / $b:.2f}')"
