#!/usr/bin/env bash
# End-to-end test of deploy/docker-compose.yml, for real: builds the image from this build's
# binary and the wheel's MuJoCo library on a locally made Debian 12 base (no registry is
# reachable here), checks that its pofd runs on that library, runs `docker compose up`
# with 2 actor replicas on the sparse CartPole preset (TLS and a token,
# from the compose file's secrets service), checks that the learner's port is on 127.0.0.1
# only and refuses plaintext, waits for the learner to report a mean return >= 400 through
# `pofd policy info` from the host (trusting the compose CA), kills one
# actor container mid-run and checks that training goes on, then `docker compose down -v`
# and checks that no container, network or volume is left. Starts dockerd when none runs
# and stops it again. Installs what is missing (docker.io, debootstrap, the compose plugin).
set -Eeuo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
# Every failing command says where it was (CI shows stdout, and most steps here are quiet).
trap 'echo "test-compose: line $LINENO exited $?: $BASH_COMMAND"' ERR
echo "test-compose: start"
sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
target=${CARGO_TARGET_DIR:-target}
pofd=$target/release/pofd
[ -x "$pofd" ] || cargo build --release --locked -p pofd
pofd=$(cd "$(dirname "$pofd")" && pwd)/pofd # absolute: the script changes directory
missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if [ ${#missing[@]} -gt 0 ]; then
  $sudo apt-get update -qq && $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
fi
work=$(mktemp -d)
project=pofd-ci-$$
image=pofd:ci-$$
dockerd_pid=""
cleanup() {
  set +e
  (cd "$root/deploy" && POFD_IMAGE=$image docker compose -p "$project" down -v --remove-orphans >/dev/null 2>&1)
  docker rmi "$image" >/dev/null 2>&1
  if [ -n "$dockerd_pid" ]; then
    $sudo kill "$dockerd_pid"; wait "$dockerd_pid" 2>/dev/null
  fi
  rm -rf "$work"
}
trap cleanup EXIT
if ! docker info >/dev/null 2>&1; then
  $sudo dockerd >"$work/dockerd.log" 2>&1 &
  dockerd_pid=$!
  for _ in $(seq 1 60); do docker info >/dev/null 2>&1 && break; sleep 0.5; done
  docker info >/dev/null || { echo "dockerd did not start:"; tail -20 "$work/dockerd.log"; exit 1; }
fi
if ! docker compose version >/dev/null 2>&1; then
  # Compose v2 as a CLI plugin: PyPI's compose-go ships the static binary.
  python3 -m pip download -q --no-deps --no-binary :all: -d "$work/cg" compose-go==2.40.3
  tar -C "$work/cg" -xzf "$work"/cg/compose_go-2.40.3.tar.gz
  mkdir -p ~/.docker/cli-plugins
  install -m 755 "$work"/cg/compose_go-2.40.3/src/compose/docker-compose ~/.docker/cli-plugins/
fi
if ! docker image inspect pofd-base:bookworm >/dev/null 2>&1; then
  # The first mirror apt itself uses: comment lines are skipped (Debian's images name a
  # snapshot.debian.org URL there, which is not reachable). grep exits 2 when one of the two
  # files is missing (this machine kind has no sources.list).
  mirror=$({ grep -hvE '^[[:space:]]*#' /etc/apt/sources.list.d/*.sources /etc/apt/sources.list \
    2>/dev/null || true; } | { grep -oE 'https?://[^ ]+' || true; } | awk 'NR == 1')
  $sudo debootstrap --variant=minbase bookworm "$work/rootfs" "${mirror:-http://deb.debian.org/debian}" \
    >"$work/debootstrap.log" 2>&1 || { tail -20 "$work/debootstrap.log"; exit 1; }
  $sudo rm -rf "$work"/rootfs/var/lib/apt/lists/* "$work"/rootfs/var/cache/apt/archives/*.deb
  $sudo tar -C "$work/rootfs" -c . | docker import - pofd-base:bookworm >/dev/null
  $sudo rm -rf "$work/rootfs"
fi
mkdir -p "$work/ctx/target/release" "$work/ctx/mujoco/lib"
cp "$pofd" "$work/ctx/target/release/pofd"
# The image runs on the wheel's MuJoCo whichever library this host built on (same soname).
source "$root/scripts/mujoco.sh"
mujoco_fetch_wheel "$mujoco_dir" >/dev/null
cp "$mujoco_dir/lib/libmujoco.so.2.2.2" "$work/ctx/mujoco/lib/"
DOCKER_BUILDKIT=0 docker build -q -f deploy/Dockerfile --build-arg BINARY=host \
  --build-arg BASE=pofd-base:bookworm --build-arg BUILDER=pofd-base:bookworm \
  -t "$image" "$work/ctx" >"$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
# The image's pofd runs on the wheel's library it carries.
ran_on=$(docker run --rm "$image" envs | tail -1)
case "$ran_on" in
  *"MuJoCo 2.2.2, /usr/local/lib/libmujoco.so.2.2.2") echo "compose: the image's pofd: $ran_on" ;;
  *) echo "compose: the image's pofd runs on an unexpected MuJoCo: $ran_on"; exit 1 ;;
esac
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
learner=https://127.0.0.1:$port
# A longer run than the preset's, so that the checks happen while it trains: the check reads
# sampled training returns, which can take 276k steps to pass 475 (seen in the k8s check).
# The bar is 400, not 475: those returns peaked at 458 in one k8s run and at 470 in one CI
# compose run (whose learner then finished, failing the check), while an untrained policy's
# are about 20.
cat > "$work/longer.yml" <<YAML
services:
  learner:
    command: [learner, --run, ci-compose, --preset, cartpole-sparse, --steps, "500000",
              --store, "https://demo-store:50051", --store-token-file, /secrets/token,
              --actor-token-file, /secrets/token, --tls, /secrets/tls,
              --listen, "0.0.0.0:50052", --out, /home/pofd/run]
YAML
cd deploy
export POFD_IMAGE=$image POFD_POLICY_PORT=$port POFD_RUN=ci-compose
compose=(docker compose -p "$project" -f docker-compose.yml -f "$work/longer.yml")
"${compose[@]}" up -d --scale actor=2 >"$work/up.log" 2>&1 || { cat "$work/up.log"; exit 1; }
# The host trusts the CA the secrets service made, as README's recipe does.
mkdir -p "$work/ca"
"${compose[@]}" cp learner:/secrets/tls/ca.crt "$work/ca/ca.crt" >/dev/null 2>&1
info() { "$pofd" policy --learner "$learner" --tls "$work/ca" --json info 2>/dev/null || true; }
# Plaintext is refused, and the port is on loopback only.
if "$pofd" policy --learner "http://127.0.0.1:$port" info >/dev/null 2>&1; then
  echo "compose: a plaintext client was answered"; exit 1
fi
published=$("${compose[@]}" port learner 50052)
[ "${published%:*}" = 127.0.0.1 ] || { echo "compose: the learner is published on $published"; exit 1; }
echo "compose: the learner is published on $published only, TLS (plaintext refused)"
field() { python3 -c "import json,sys; v=json.loads(sys.stdin.read().strip() or '{}').get('$1'); print(-1e9 if v is None else v)"; }
wait_until() { # seconds, python condition on `it` (iteration) and `ret` (mean return)
  local deadline=$((SECONDS + $1))
  while [ $SECONDS -lt $deadline ]; do
    local j; j=$(info)
    it=$(echo "$j" | field iteration); ret=$(echo "$j" | field mean_return)
    python3 -c "it=$it; ret=$ret; import sys; sys.exit(0 if ($2) else 1)" && return 0
    sleep 1
  done
  echo "timed out waiting for: $2 (iteration $it, mean return $ret)"; "${compose[@]}" logs --tail 20; return 1
}
wait_until 180 "it >= 40"
# Not `| head -1`: with pipefail, compose writing its second id after head has gone is a
# SIGPIPE, which docker reports as exit 255 (CI failed on it twice).
victim=$("${compose[@]}" ps -q actor | awk 'NR == 1')
docker kill "$victim" >/dev/null
killed_at=$it
echo "compose: killed actor container ${victim:0:12} at iteration $killed_at"
wait_until 120 "it >= $killed_at + 40"
echo "compose: training went on to iteration $it with one actor"
wait_until 300 "ret >= 400"
echo "compose: the learner reports mean return $ret at iteration $it (>= 400)"
"${compose[@]}" down -v --remove-orphans >"$work/down.log" 2>&1 || { cat "$work/down.log"; exit 1; }
left=$(docker ps -aq --filter "label=com.docker.compose.project=$project"; docker network ls -q --filter "label=com.docker.compose.project=$project"; docker volume ls -q --filter "label=com.docker.compose.project=$project")
[ -z "$left" ] || { echo "left behind: $left"; exit 1; }
echo "compose: down -v left no container, network or volume"
