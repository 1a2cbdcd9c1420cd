#!/usr/bin/env bash
# Builds the image recall:local from the release binary, with no registry: the image's
# root file system is the stripped `recall` binary plus exactly the shared libraries it
# loads (as ldd lists them), imported with `docker import`. Nothing is pulled and the
# project is not compiled a second time when a binary is given.
#
#   bash deploy/build-image.sh                      # builds target/release/recall first
#   bash deploy/build-image.sh --binary PATH        # an already built binary
#   bash deploy/build-image.sh --tag recall:test    # another tag
set -euo pipefail
cd "$(dirname "$0")/.."

binary=""
tag="recall:local"
while [ $# -gt 0 ]; do
    case "$1" in
        --binary) binary="$2"; shift 2 ;;
        --tag) tag="$2"; shift 2 ;;
        *) echo "build-image.sh: unknown argument '$1' (expected --binary PATH or --tag TAG)" >&2; exit 2 ;;
    esac
done
if [ -z "$binary" ]; then
    cargo build --release --bin recall
    binary="target/release/recall"
fi
if [ ! -x "$binary" ]; then
    echo "build-image.sh: $binary is not an executable file" >&2
    exit 2
fi

root="$(mktemp -d)"
trap 'rm -rf "$root"' EXIT
mkdir -p "$root/usr/local/bin" "$root/etc" "$root/tmp" "$root/runs"
chmod 1777 "$root/tmp"
strip --strip-all -o "$root/usr/local/bin/recall" "$binary"
# Every library the dynamic loader maps, the loader itself included, at its own path.
ldd "$binary" | grep -o '/[^ ]*' | while read -r library; do
    mkdir -p "$root$(dirname "$library")"
    cp -L "$library" "$root$library"
done
# Host names (the compose services) resolve through Docker's DNS.
printf 'hosts: files dns\n' > "$root/etc/nsswitch.conf"

previous=$(docker image inspect --format '{{.Id}}' "$tag" 2>/dev/null || true)
tar -C "$root" -c . | docker import \
    --change 'ENTRYPOINT ["/usr/local/bin/recall"]' \
    --change 'WORKDIR /' \
    - "$tag" > /dev/null
# The image the tag named before, unless a container still uses it.
if [ -n "$previous" ] && [ "$previous" != "$(docker image inspect --format '{{.Id}}' "$tag")" ]; then
    docker image rm "$previous" > /dev/null 2>&1 || true
fi
size=$(docker image inspect "$tag" --format '{{.Size}}')
echo "built $tag: $((size / 1000000)) MB"
