#!/usr/bin/env bash
# Installs libprogrape under a prefix: lib/libprogrape.{so,a}, include/{progrape.h,gp5util.h},
# lib/pkgconfig/progrape.pc.
#
#   scripts/install-lib.sh [PREFIX]        (default /usr/local; PROFILE=debug for a debug build)
#
# A small script rather than cargo-c: `cargo install cargo-c` compiles for many minutes on
# two cores, and what it would do here (build the cdylib/staticlib, copy two headers,
# write a .pc file) is a few lines. The headers are the committed ones (progrape.h is
# checked against cbindgen by `cargo test -p progrape --test c_abi`).
set -euo pipefail
cd "$(dirname "$0")/.."
prefix="${1:-/usr/local}"
profile="${PROFILE:-release}"
if [ "$profile" = release ]; then
    cargo build --release -p progrape --lib
else
    # --workspace: the workspace's feature resolution (a plain build does not unify the
    # dev-dependencies' features, so CI still compiles a few dependencies again here, about
    # 45 s).
    cargo build --workspace --lib
fi
target="${CARGO_TARGET_DIR:-target}/$profile"
version="$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -1)"
install -d "$prefix/lib/pkgconfig" "$prefix/include"
install -m 0755 "$target/libprogrape.so" "$prefix/lib/libprogrape.so"
install -m 0644 "$target/libprogrape.a" "$prefix/lib/libprogrape.a"
install -m 0644 runtime/include/progrape.h runtime/include/gp5util.h "$prefix/include/"
sed -e "s|@PREFIX@|$prefix|" -e "s|@VERSION@|$version|" runtime/progrape.pc.in \
    >"$prefix/lib/pkgconfig/progrape.pc"
echo "installed libprogrape $version ($profile) under $prefix"
echo "  cc prog.c \$(PKG_CONFIG_PATH=$prefix/lib/pkgconfig pkg-config --cflags --libs progrape)"
