#!/usr/bin/env bash
# Test certificates for the broker's TLS listener (`make certs`, `make client-cert NAME=...`), with openssl:
#   certs.sh server <dir> <name-or-address>...   a CA (made once) and a server certificate for those
#                                                names (issued again when the list changes or when it
#                                                expires within $FGC_TLS_RENEW_DAYS days)
#   certs.sh client <dir> <name>                 <dir>/clients/<name>.{crt,key}, CN=<name>, signed by the CA
# Keys are 0600 in a 0700 directory; certificates are public (0644). ECDSA P-256 keys, validity
# $FGC_TLS_DAYS days (default 825) for server and clients, $FGC_CA_DAYS (default 3650) for the CA: the
# CA outlives many server certificates, and the operators' copies of ca.crt stay valid across renewals.
# A real deployment may use its own CA: put its files at the same names.
set -euo pipefail
days=${FGC_TLS_DAYS:-825}
ca_days=${FGC_CA_DAYS:-3650}
renew_days=${FGC_TLS_RENEW_DAYS:-30}
usage() { echo "usage: $0 server <dir> <name-or-address>... | client <dir> <name>" >&2; exit 2; }
(($# >= 3)) || usage
mode=$1 dir=$2
shift 2
umask 077
mkdir -p "$dir"
chmod 700 "$dir"

newkey=(-newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes)

make_ca() {
  if [[ -f $dir/ca.crt && -f $dir/ca.key ]]; then
    # never replaced by itself (every operator holds a copy): say so while there is time to act
    openssl x509 -in "$dir/ca.crt" -noout -checkend $((renew_days * 86400)) >/dev/null ||
      echo "certs: WARNING: the CA $dir/ca.crt expires within $renew_days days: move it aside, make certs, hand out the new ca.crt" >&2
    return
  fi
  openssl req -x509 "${newkey[@]}" -keyout "$dir/ca.key" -out "$dir/ca.crt" -days "$ca_days" \
    -subj "/CN=fgc test CA ($(hostname))" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
  chmod 644 "$dir/ca.crt"
  echo "certs: new CA $dir/ca.crt"
}

# sign <common name> <output path without suffix> <x509 extensions, one a line>
sign() {
  openssl req -new "${newkey[@]}" -keyout "$2.key" -out "$2.csr" -subj "/CN=$1" 2>/dev/null
  openssl x509 -req -in "$2.csr" -CA "$dir/ca.crt" -CAkey "$dir/ca.key" -CAcreateserial -days "$days" \
    -out "$2.crt" -extfile <(printf '%s\n' "$3") 2>/dev/null
  rm -f "$2.csr"
  chmod 644 "$2.crt"
}

case $mode in
  server)
    make_ca
    san=""
    for h in "$@"; do
      if [[ $h =~ ^[0-9.]+$ || $h == *:* ]]; then san+="IP:$h,"; else san+="DNS:$h,"; fi
    done
    san=${san%,}
    if [[ -f $dir/server.crt && -f $dir/server.key && -f $dir/server.names && $(<"$dir/server.names") == "$san" ]] &&
      openssl x509 -in "$dir/server.crt" -noout -checkend $((renew_days * 86400)) >/dev/null &&
      openssl verify -CAfile "$dir/ca.crt" "$dir/server.crt" >/dev/null 2>&1; then
      exit 0  # already issued for exactly these names by this CA, and valid beyond the renewal window
    fi
    sign "$1" "$dir/server" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$san"
    echo "$san" >"$dir/server.names"
    echo "certs: server certificate $dir/server.crt for $san"
    ;;
  client)
    [[ -f $dir/ca.crt && -f $dir/ca.key ]] || { echo "certs: no CA in $dir (make certs first)" >&2; exit 1; }
    [[ $1 =~ ^[A-Za-z0-9_-]{1,64}$ ]] || { echo "certs: bad client name '$1'" >&2; exit 2; }
    mkdir -p "$dir/clients"
    sign "$1" "$dir/clients/$1" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
    echo "certs: client certificate $dir/clients/$1.crt (key $dir/clients/$1.key)"
    ;;
  *) usage ;;
esac
