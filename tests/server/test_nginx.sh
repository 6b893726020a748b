#!/bin/sh
# docs/examples/nginx-codetalker.conf in front of `codetalker serve`, both on loopback:
# the example as it is, only its ports and paths rewritten, then requests through nginx.
# Usage: test_nginx.sh CODETALKER_CLI EXAMPLE_CONF WORK_DIR. Exit 77 (skipped) without nginx.
set -eu
cli=$1 conf=$2 work=$3
nginx=$(command -v nginx || ls /usr/sbin/nginx 2>/dev/null || true)
[ -n "$nginx" ] || { echo "nginx not installed (scripts/setup.sh installs nginx-light): skipped"; exit 77; }
command -v curl >/dev/null || { echo "FAIL: curl not installed (scripts/setup.sh)"; exit 1; }

mkdir -p "$work"
tmp=$(mktemp -d "$work/nginx.XXXXXX")
server_pid=
cleanup() {
  if [ -f "$tmp/nginx.pid" ]; then  # nginx runs as a daemon: stop it and wait up to 5 s
    pid=$(cat "$tmp/nginx.pid")
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  fi
  [ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT
trap 'exit 1' INT TERM
fail() { echo "FAIL: $*"; [ -f "$tmp/error.log" ] && tail -20 "$tmp/error.log"; exit 1; }

# The server as the example's comment says, on a free port (its first stdout line names it).
"$cli" serve -q --port 0 --allow-host codetalker.example --max-per-address 256 >"$tmp/serve.out" 2>"$tmp/serve.err" &
server_pid=$!
backend=
for _ in $(seq 1 240); do
  backend=$(sed -n 's|^listening on http://127\.0\.0\.1:\([0-9]*\)/$|\1|p' "$tmp/serve.out")
  [ -n "$backend" ] && break
  kill -0 "$server_pid" 2>/dev/null || { cat "$tmp/serve.err"; fail "codetalker serve exited"; }
  sleep 0.25
done
[ -n "$backend" ] || fail "codetalker serve did not say where it listens within 60 s"

# nginx: the example with a free loopback port, temp folders and logs under $tmp. As root its
# workers run as nobody, who must reach those folders.
chmod 755 "$tmp"
mkdir -p "$tmp/body" "$tmp/proxy" && chmod 777 "$tmp/body" "$tmp/proxy"
started=
for _ in 1 2 3; do  # a port free when asked may be taken before nginx binds it
  port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  sed -e "s|server 127\.0\.0\.1:8080;|server 127.0.0.1:$backend;|" \
      -e "s|listen 80;|listen 127.0.0.1:$port;|" \
      -e "s|access_log /var/log/nginx/codetalker\.access\.log;|access_log $tmp/access.log;|" \
      -e "s|^http {|http {\n    client_body_temp_path $tmp/body;\n    proxy_temp_path $tmp/proxy;|" \
      "$conf" >"$tmp/nginx.conf"
  for want in "server 127.0.0.1:$backend;" "listen 127.0.0.1:$port;" "access_log $tmp/access.log;" \
              "client_body_temp_path $tmp/body;"; do
    grep -qF "$want" "$tmp/nginx.conf" || fail "the example no longer has the line this test rewrites into '$want'"
  done
  if "$nginx" -p "$tmp" -c "$tmp/nginx.conf" -g "pid $tmp/nginx.pid; error_log $tmp/error.log;" 2>"$tmp/nginx.err"; then
    started=1; break
  fi
  cat "$tmp/nginx.err"
done
[ -n "$started" ] || fail "nginx did not start"
url=http://127.0.0.1:$port
for _ in $(seq 1 40); do curl -s --max-time 2 -o /dev/null "$url/healthz" && break; sleep 0.25; done

# status_of OUT ARGS...: the HTTP status of a request through nginx, its body in OUT.
status_of() { out=$1; shift; curl -s --max-time 120 -o "$out" -w '%{http_code}' "$@" || true; }

s=$(status_of "$tmp/health" "$url/healthz")
[ "$s" = 200 ] && [ "$(cat "$tmp/health")" = ok ] || fail "GET /healthz: $s $(cat "$tmp/health")"

# A short speech file (the server's own sample sentence) animated through the proxy: .npy.
s=$(status_of "$tmp/sample.wav" "$url/v1/sample.wav")
[ "$s" = 200 ] || fail "GET /v1/sample.wav: $s"
s=$(status_of "$tmp/anim.npy" -H 'Content-Type: audio/wav' --data-binary @"$tmp/sample.wav" "$url/v1/animate")
[ "$s" = 200 ] || fail "POST /v1/animate: $s $(head -c 300 "$tmp/anim.npy")"
[ "$(head -c 6 "$tmp/anim.npy" | od -An -c | tr -d ' \n')" = '223NUMPY' ] || fail "/v1/animate's answer is not a .npy"
[ "$(wc -c <"$tmp/anim.npy")" -gt 10000 ] || fail "/v1/animate's .npy is too small: $(wc -c <"$tmp/anim.npy") bytes"

# The viewer's way: a POST under the public name with its Origin; Host passed on, so the
# server's rebinding and cross-origin checks accept it. Another name is refused by the server.
s=$(status_of "$tmp/named.npy" -H "Host: codetalker.example:$port" -H "Origin: http://codetalker.example:$port" \
    -H 'Content-Type: audio/wav' --data-binary @"$tmp/sample.wav" "$url/v1/animate")
[ "$s" = 200 ] || fail "POST /v1/animate as http://codetalker.example:$port: $s $(head -c 300 "$tmp/named.npy")"
s=$(status_of "$tmp/rebound" -H "Host: attacker.example:$port" "$url/v1/models")
[ "$s" = 403 ] || fail "GET /v1/models with Host attacker.example: $s, not 403"

# A stream through the unbuffered location: open, push 1 s of silence, finish.
s=$(status_of "$tmp/stream" -X POST "$url/v1/streams")
[ "$s" = 201 ] || fail "POST /v1/streams: $s $(cat "$tmp/stream")"
id=$(sed -n 's/.*"id": *"\([0-9a-f]*\)".*/\1/p' "$tmp/stream")
[ -n "$id" ] || fail "no stream id in $(cat "$tmp/stream")"
head -c 32000 /dev/zero >"$tmp/pcm"
s=$(status_of "$tmp/frames" -H 'Content-Type: application/octet-stream' -H 'Transfer-Encoding: chunked' \
    --data-binary @"$tmp/pcm" "$url/v1/streams/$id")
[ "$s" = 200 ] || fail "chunked push to the stream: $s $(head -c 300 "$tmp/frames")"
s=$(status_of "$tmp/frames" -X POST "$url/v1/streams/$id/finish")
[ "$s" = 200 ] || fail "finish the stream: $s $(head -c 300 "$tmp/frames")"

# Over client_max_body_size (20 MiB): 413 from nginx itself (its HTML page, not the server's JSON).
head -c 21000000 /dev/zero >"$tmp/big"
s=$(status_of "$tmp/big.out" -H 'Content-Type: audio/wav' --data-binary @"$tmp/big" "$url/v1/animate")
[ "$s" = 413 ] && grep -q '<center>nginx</center>' "$tmp/big.out" || fail "21 MB body: $s $(head -c 300 "$tmp/big.out"), not nginx's 413"
rm -f "$tmp/big"

# Header bombs: 200 lines of 1 KB (200 KB of head), one line of 20 KB: 4xx from nginx.
i=0; : >"$tmp/headers"
while [ $i -lt 200 ]; do printf 'X-Bomb-%d: %01000d\n' $i 0 >>"$tmp/headers"; i=$((i + 1)); done
s=$(status_of "$tmp/bomb" -H @"$tmp/headers" "$url/healthz")
case $s in 4??) ;; *) fail "200 KB of headers: $s, not 4xx" ;; esac
s=$(status_of "$tmp/bomb" -H "X-Bomb: $(printf '%020000d' 0)" "$url/healthz")
case $s in 4??) ;; *) fail "a 20 KB header: $s, not 4xx" ;; esac

# After all that, both still answer.
s=$(status_of "$tmp/health" "$url/healthz")
[ "$s" = 200 ] || fail "GET /healthz after the attacks: $s"
kill -0 "$server_pid" || fail "codetalker serve died"
echo "nginx example: healthz, animate (.npy), named Host + Origin, rebinding 403, stream, 413, header bombs 4xx: ok"
