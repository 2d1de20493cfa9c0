#!/usr/bin/env bash
# Installs libprogrape under target/c-prefix (scripts/install-lib.sh), builds the C example
# with cc and pkg-config against that prefix, and runs it on the mock device.
#   scripts/c-examples.sh          (PROFILE=release for an optimised library; default debug,
#                                   which `cargo test --workspace` has built already)
set -euo pipefail
cd "$(dirname "$0")/.."
export PROFILE="${PROFILE:-debug}"
prefix="$PWD/target/c-prefix"
bash scripts/install-lib.sh "$prefix"
export PKG_CONFIG_PATH="$prefix/lib/pkgconfig"
export LD_LIBRARY_PATH="$prefix/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
out="$PWD/target/c-examples"
mkdir -p "$out"
echo "pkg-config --cflags --libs progrape: $(pkg-config --cflags --libs progrape)"
cc -O2 -Wall -Werror examples/c/plummer.c $(pkg-config --cflags --libs progrape) -lm -o "$out/plummer"
PROGRAPE_DEVICE=mock "$out/plummer" 512 16 | tee "$out/plummer.txt"
grep -q "relative energy error" "$out/plummer.txt"
# The same on two mock boards: the library splits i over them, the bits stay the same.
PROGRAPE_DEVICE=mock:2 "$out/plummer" 512 16 >"$out/plummer2.txt"
if ! diff <(grep -v pipelines "$out/plummer.txt") <(grep -v pipelines "$out/plummer2.txt"); then
    echo "mock:2 differs from mock" >&2
    exit 1
fi
echo "C example: ok (mock and mock:2 agree line for line)"
# The SPH calls (progrape_sph_*): a lattice step on the mock against float64, adapt_h, the
# error paths (runtime/tests/c/sph.c).
cc -O2 -Wall -Werror runtime/tests/c/sph.c $(pkg-config --cflags --libs progrape) -lm -o "$out/sph"
PROGRAPE_DEVICE=mock "$out/sph" mock | tee "$out/sph.txt" | tail -1
grep -q "sph: all ok" "$out/sph.txt"
