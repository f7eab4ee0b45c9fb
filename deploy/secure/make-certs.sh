#!/usr/bin/env bash
# Makes the secure deployment's certificates with openssl: a certificate authority, and one key and certificate
# per role, each with the role as its common name (CN), which the router's access control matches
# (`cert_common_names` in router.json5). The router's certificate also names the hosts clients reach it by.
#
#   deploy/secure/make-certs.sh OUTDIR [ROLE...]     # default roles: router plant monitor prognostics operator viewer
#
# OUTDIR receives ca.pem (the authority's certificate, for every role), ca.key (keep it offline: it signs new
# roles), and <role>.pem / <role>.key. An existing ca.pem/ca.key in OUTDIR is reused, so running it again with a new
# role (an operator `alice`, say) adds that role under the same authority; an existing role is re-issued (rotation).
# Nothing here is committed: the keys are made on the host that runs the deployment.
set -euo pipefail
out="${1:?usage: make-certs.sh OUTDIR [ROLE...]}"
shift
roles=("$@")
[ ${#roles[@]} -gt 0 ] || roles=(router plant monitor prognostics operator viewer)
command -v openssl >/dev/null || { echo "make-certs: openssl is required" >&2; exit 1; }
mkdir -p "$out"
umask 077
days="${EHA_CERT_DAYS:-825}"
# The names clients reach the router by (compose service name, loopback); more with EHA_ROUTER_SANS="DNS:a,IP:b".
router_sans="DNS:router,DNS:localhost,IP:127.0.0.1${EHA_ROUTER_SANS:+,$EHA_ROUTER_SANS}"
if [ ! -s "$out/ca.key" ] || [ ! -s "$out/ca.pem" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca.key" 2>/dev/null
  openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/CN=eha-health CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.pem"
fi
for role in "${roles[@]}"; do
  [[ "$role" =~ ^[A-Za-z0-9_-]+$ ]] || { echo "make-certs: bad role name '$role'" >&2; exit 1; }
  if [ "$role" = router ]; then sans="$router_sans"; eku="serverAuth,clientAuth"; else sans="DNS:$role"; eku="clientAuth,serverAuth"; fi
  ext=$(mktemp)
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\nextendedKeyUsage=%s\nsubjectAltName=%s\n' "$eku" "$sans" > "$ext"
  # PKCS#8 private keys, as rustls (zenoh's TLS) reads them.
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$role.key" 2>/dev/null
  openssl req -new -key "$out/$role.key" -subj "/CN=$role" -out "$out/$role.csr"
  openssl x509 -req -in "$out/$role.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial -sha256 \
    -days "$days" -extfile "$ext" -out "$out/$role.pem" 2>/dev/null
  rm -f "$out/$role.csr" "$ext"
done
rm -f "$out/ca.srl"
# Certificates readable by all, keys by their owner only (give a container its own key, owned by its user).
chmod 644 "$out"/*.pem
chmod 600 "$out"/*.key
# The containers run as user 10001 (deploy/Dockerfile): run as root (on the deployment's host), hand them the role
# keys (EHA_KEY_OWNER overrides; the authority's key stays root's).
if [ "$(id -u)" = 0 ]; then
  for role in "${roles[@]}"; do chown "${EHA_KEY_OWNER:-10001:10001}" "$out/$role.key"; done
fi
echo "certificates for ${roles[*]} in $out (CA: $out/ca.pem)"
