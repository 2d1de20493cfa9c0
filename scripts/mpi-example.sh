#!/usr/bin/env bash
# The MPI example (examples/mpi/ring.c): Open MPI ranks each drive their own (mock) board
# and pass j-particles round a ring; the result must equal one process doing the same
# blocks, bit for bit. Needs libopenmpi-dev and openmpi-bin (.ci/run installs them) and
# the library under target/c-prefix (scripts/c-examples.sh installs it; done here if not).
set -euo pipefail
cd "$(dirname "$0")/.."
prefix="$PWD/target/c-prefix"
[ -f "$prefix/lib/pkgconfig/progrape.pc" ] || PROFILE="${PROFILE:-debug}" bash scripts/install-lib.sh "$prefix"
export PKG_CONFIG_PATH="$prefix/lib/pkgconfig"
export LD_LIBRARY_PATH="$prefix/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
out="$PWD/target/mpi-example"
mkdir -p "$out"
mpicc -O2 -Wall -Werror examples/mpi/ring.c $(pkg-config --cflags --libs progrape) -lm -o "$out/ring"
export PROGRAPE_DEVICE=mock
root=()
[ "$(id -u)" = 0 ] && root=(--allow-run-as-root)
mpirun "${root[@]}" --oversubscribe -x PROGRAPE_DEVICE -x LD_LIBRARY_PATH -np 2 \
    "$out/ring" 1024 2 "$out/two.bin"
"$out/ring" 1024 2 "$out/one.bin"
cmp "$out/two.bin" "$out/one.bin"
echo "MPI example: 2 ranks on 2 mock boards equal one process bit for bit ($(stat -c %s "$out/one.bin") bytes)"
