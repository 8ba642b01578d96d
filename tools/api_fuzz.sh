#!/usr/bin/env bash
# Property-based API testing: schemathesis generates requests from /api/openapi.json of a
# running server (fresh database, simulated device) and checks that none gets a server
# error and every documented response matches its schema.
# Usage: tools/api_fuzz.sh [path/to/rehab-console]   (EXAMPLES=N per operation, default 25)
set -euo pipefail

bin=${1:-target/release/rehab-console}
examples=${EXAMPLES:-25}
dir=$(mktemp -d)
log="$dir/server.out"
password=fuzz-admin-password

REHAB_ADMIN_PASSWORD=$password RUST_LOG=warn "$bin" serve --bind 127.0.0.1:0 --data-dir "$dir" >"$log" 2>"$dir/server.err" &
server=$!
trap 'kill $server 2>/dev/null || true; wait $server 2>/dev/null || true; rm -rf "$dir"' EXIT

# The server prints its address once it listens.
for _ in $(seq 1 100); do
    base=$(sed -n 's/.*listening on \(http:[^ ]*\).*/\1/p' "$log")
    [ -n "$base" ] && break
    kill -0 $server 2>/dev/null || { cat "$dir/server.err"; exit 1; }
    sleep 0.1
done
[ -n "$base" ] || { echo "the server did not start"; exit 1; }

jar="$dir/cookies"
curl -sf -c "$jar" -H 'content-type: application/json' \
    -d "{\"username\":\"admin\",\"password\":\"$password\"}" "$base/api/auth/login" >/dev/null
token=$(curl -sf -b "$jar" -H 'content-type: application/json' -d '{"name":"schemathesis"}' \
    "$base/api/auth/tokens" | python3 -c 'import json,sys; print(json.load(sys.stdin)["secret"])')
# A patient and a trajectory, so generated requests can hit existing records too.
curl -sf -b "$jar" -H 'content-type: application/json' \
    -d '{"identifier":"F-1","name":"Fuzz Patient","body_mass_kg":70}' "$base/api/patients" >/dev/null

schemathesis run "$base/api/openapi.json" \
    --header "Authorization: Bearer $token" \
    --checks not_a_server_error,response_schema_conformance \
    --max-examples "$examples" \
    --seed 1 \
    --no-color
# The server must still be up and serving.
curl -sf -H "Authorization: Bearer $token" "$base/api/auth/me" >/dev/null
echo "api fuzz: the server survived"
