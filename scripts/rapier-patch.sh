#!/usr/bin/env bash
# The patch of issue 32 as a reviewable diff: vendor/rapier3d-f64 (the vendored, patched crate)
# against the published rapier3d-f64 0.36.1 that cargo unpacks into ~/.cargo/registry/src.
#
# Usage: scripts/rapier-patch.sh           rewrite vendor/rapier3d-f64.patch
#        scripts/rapier-patch.sh --check   fail if vendor/rapier3d-f64.patch is not the diff
#        scripts/rapier-patch.sh --test    run rapier's own multibody tests on the vendored crate
#        scripts/rapier-patch.sh --dims    `cargo check` the vendored sources as rapier2d-f64 and
#                                          rapier3d (f32): rapier's sources are shared between
#                                          dimensions and precisions by features
# Env:   RAPIER_PRISTINE  the published crate's directory (default: found in the cargo registry;
#                         `cargo fetch` puts it there)
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=0.36.1
VENDORED=vendor/rapier3d-f64
PATCH=vendor/rapier3d-f64.patch

pristine() {
    if [ -n "${RAPIER_PRISTINE:-}" ]; then
        echo "$RAPIER_PRISTINE"
        return
    fi
    local d
    for d in "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/rapier3d-f64-"$VERSION"; do
        [ -d "$d" ] && { echo "$d"; return; }
    done
    # Not unpacked yet (the workspace builds the vendored copy): let cargo fetch it into a
    # scratch project.
    local tmp
    tmp=$(mktemp -d)
    mkdir "$tmp/src" && : >"$tmp/src/lib.rs"
    printf '[package]\nname = "fetch-rapier"\nversion = "0.0.0"\nedition = "2024"\n[dependencies]\nrapier3d-f64 = "=%s"\n' \
        "$VERSION" >"$tmp/Cargo.toml"
    cargo fetch --quiet --manifest-path "$tmp/Cargo.toml" >&2
    rm -rf "$tmp"
    for d in "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/rapier3d-f64-"$VERSION"; do
        [ -d "$d" ] && { echo "$d"; return; }
    done
    echo "scripts/rapier-patch.sh: rapier3d-f64-$VERSION not found in the cargo registry" >&2
    return 1
}

# The diff, with paths relative to the crate root (`patch -p1` in a pristine copy applies it).
# `.cargo-ok` is cargo's unpack marker, not part of the crate. `diff` exits 1 when files differ.
make_diff() {
    local src
    src=$(pristine)
    local tmp
    tmp=$(mktemp -d)
    cp -a "$src" "$tmp/a"
    cp -a "$VENDORED" "$tmp/b"
    rm -f "$tmp/a/.cargo-ok" "$tmp/b/.cargo-ok"
    (cd "$tmp" && LC_ALL=C TZ=UTC diff -ruN a b) || [ $? -eq 1 ]
    rm -rf "$tmp"
}

case "${1:-}" in
"")
    make_diff | sed -E 's/^(---|\+\+\+) ([^\t]*)\t.*/\1 \2/' >"$PATCH"
    echo "wrote $PATCH ($(grep -c '^diff ' "$PATCH" || true) files, $(wc -l <"$PATCH") lines)"
    ;;
--check)
    if make_diff | sed -E 's/^(---|\+\+\+) ([^\t]*)\t.*/\1 \2/' | cmp -s - "$PATCH"; then
        echo "$PATCH is the diff of $VENDORED against the published crate"
    else
        echo "$PATCH is stale: run scripts/rapier-patch.sh" >&2
        exit 1
    fi
    ;;
--test)
    # rapier's own tests of the multibody (its unit tests under dynamics::joint::multibody_joint,
    # including multibody_regression_tests.rs, as published), then the patch's own tests there.
    cargo test --release --manifest-path "$VENDORED/Cargo.toml" --lib -- multibody
    ;;
--dims)
    # The published crate's manifest, renamed: rapier's other crates are the same sources with
    # another parry and other default features.
    base="${CARGO_TARGET_DIR:-target}/rapier-dims"
    # rapier2d (f32) is not checked: its soft-body code does not compile against parry2d 0.31.1
    # (no `transformation::VolumeMesh`), the published sources' as much as the patched ones'.
    for v in "2d f64 parry2d-f64 rapier2d_f64" "3d f32 parry3d rapier3d"; do
        set -- $v
        n=${1%d} # 2 or 3
        dir="$base/$1-$2"
        rm -rf "$dir" && mkdir -p "$dir"
        cp -a "$VENDORED/src" "$dir/src"
        sed -e "s/parry3d-f64/$3/g" -e "s/name = \"rapier3d_f64\"/name = \"$4\"/" \
            -e "s/^name = \"rapier3d-f64\"/name = \"rapier-$1-$2\"/" \
            -e "s/\"dim3\",/\"dim$n\",/" -e "s/\"f64\",/\"$2\",/" \
            -e "s/^dim3 = \[\]/dim2 = []\ndim3 = []/" -e "s/^f64 = \[\]/f32 = []\nf64 = []/" \
            -e '/^\[\[test\]\]/,/^$/d' "$VENDORED/Cargo.toml" >"$dir/Cargo.toml"
        # rapier's f32 crates also depend on `wide` (SIMD blocks); the f64 one does not.
        [ "$2" = f64 ] || printf '\n[dependencies.wide]\nversion = "1"\n' >>"$dir/Cargo.toml"
        printf '\n[workspace]\n' >>"$dir/Cargo.toml" # its own, not the repository's
        echo "== rapier $1 $2"
        cargo check --quiet --lib --manifest-path "$dir/Cargo.toml"
    done
    ;;
*)
    echo "usage: $0 [--check|--test|--dims]" >&2
    exit 2
    ;;
esac
