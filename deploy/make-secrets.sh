#!/usr/bin/env bash
# Makes the credentials of a secured deployment, for a test or a lab: one user per role
# with a random password. `users.txt` is the router's user-password file (`recall router
# --users`); `<user>.cred` holds `USER:PASSWORD` for that one user (`--credentials`). The
# compose files mount them as secrets; keep them out of images and of git (deploy/secrets/
# is ignored). Existing secrets are kept unless --force is given.
#
#   bash deploy/make-secrets.sh               # into deploy/secrets/
#   bash deploy/make-secrets.sh --out DIR [--force]
set -euo pipefail

out="$(dirname "$0")/secrets"
force=false
while [ $# -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --force) force=true; shift ;;
        *) echo "make-secrets.sh: unknown argument '$1' (expected --out DIR or --force)" >&2; exit 2 ;;
    esac
done
if [ -e "$out/users.txt" ] && [ "$force" = false ]; then
    echo "make-secrets.sh: $out/users.txt exists; keeping it (--force makes new passwords)"
    exit 0
fi
mkdir -p "$out"
chmod 700 "$out"
umask 077
: > "$out/users.txt"
for user in learner replay env actor evaluator operator viewer router; do
    password="$(head -c 24 /dev/urandom | base64 | tr -d '/+=')"
    printf '%s:%s\n' "$user" "$password" >> "$out/users.txt"
    printf '%s:%s\n' "$user" "$password" > "$out/$user.cred"
done
echo "wrote $out/users.txt and one .cred file per user"
