#!/bin/sh
# Make a private certificate authority and one key pair per part of a turnpath-hil network, for
# Zenoh TLS with mutual authentication (docs/security.md). Needs only the openssl command.
#
#   sh examples/security/make-certs.sh DIR [SERVER_NAME_OR_IP ...]
#
# DIR gets ca.pem (give it to every part), ca.key (keep it offline), and <name>.pem / <name>.key
# for sim, planner, controller and operator (or the names in $TURNPATH_CERT_NAMES). The
# certificate's common name (CN) is turnpath-<name>: Zenoh access control matches it
# (cert_common_names in examples/security/sim.json5). The simulator's
# certificate also names the hosts the others connect to (default: localhost and 127.0.0.1);
# pass the simulator host's DNS names or IP addresses to add them.
set -eu
dir=${1:?usage: make-certs.sh DIR [SERVER_NAME_OR_IP ...]}
shift
mkdir -p "$dir"
umask 077
days=${TURNPATH_CERT_DAYS:-30}
names=${TURNPATH_CERT_NAMES:-sim planner controller operator}

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
    case $host in
        *[!0-9.]*) san="$san,DNS:$host" ;;
        *) san="$san,IP:$host" ;;
    esac
done

openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days "$days" \
    -subj "/CN=turnpath-hil test CA" -keyout "$dir/ca.key" -out "$dir/ca.pem" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null

for name in $names; do
    ext="$dir/$name.ext"
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=serverAuth,clientAuth"
        echo "subjectAltName=$san"
    } > "$ext"
    openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
        -subj "/CN=turnpath-$name" -keyout "$dir/$name.key" -out "$dir/$name.csr" 2>/dev/null
    openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" -CAcreateserial \
        -days "$days" -extfile "$ext" -out "$dir/$name.pem" 2>/dev/null
    rm -f "$dir/$name.csr" "$ext"
done
rm -f "$dir/ca.srl"
chmod 644 "$dir"/*.pem
echo "wrote $dir: ca.pem ca.key, and .pem/.key for: $names"
