#!/usr/bin/env bash
# Makes the credentials of a secured deployment, for a test or a lab: one user per role
# with a random password. `users.txt` is the router's user-password file (`recall router
# --users`); `<user>.cred` holds `USER:PASSWORD` for that one user (`--credentials`).
# For TLS, a private certificate authority (`ca.pem`, its key `ca.key`) and one
# certificate per user whose common name is the user (`<user>.pem`, `<user>.key`; the
# router's names the hosts `router`, `edge-router` and `localhost`). The compose files
# mount them as secrets; keep them out of images and of git (deploy/secrets/ is ignored).
# A real deployment signs its certificates with a CA it keeps offline. Existing secrets are
# kept unless --force is given. Needs openssl.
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

# The certificate authority, and a certificate per user signed by it (P-256 keys).
key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2> /dev/null; }
key "$out/ca.key"
openssl req -x509 -new -key "$out/ca.key" -out "$out/ca.pem" -days 365 -subj "/CN=recall-ca" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2> /dev/null
for user in learner replay env actor evaluator operator viewer router; do
    names="DNS:$user"
    if [ "$user" = router ]; then names="DNS:router,DNS:edge-router,DNS:localhost,IP:127.0.0.1"; fi
    key "$out/$user.key"
    openssl req -new -key "$out/$user.key" -subj "/CN=$user" -out "$out/$user.csr" 2> /dev/null
    printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' \
        "$names" > "$out/$user.ext"
    openssl x509 -req -in "$out/$user.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
        -days 365 -extfile "$out/$user.ext" -out "$out/$user.pem" 2> /dev/null
    rm "$out/$user.csr" "$out/$user.ext"
done
rm -f "$out/ca.srl"
echo "wrote $out: users.txt, and per user a .cred login and a .pem certificate with its .key"
