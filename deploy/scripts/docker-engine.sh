#!/usr/bin/env bash
# Purpose: make a Docker engine and the Compose v2 CLI plugin available on a Debian 12 machine, the one
# bootstrap .ci/run and `make test-compose` share. Idempotent: each step is skipped when already done.
#   1. the engine: Debian's docker.io (apt, as root) when dockerd is missing;
#   2. Compose v2: `go install github.com/docker/compose/v2/cmd@$COMPOSE_VERSION` (about two minutes),
#      installed as ~/.docker/cli-plugins/docker-compose and reused while that file exists; Debian's
#      docker-compose 1.29 only when Go cannot build it (it cannot read deploy/compose.yaml, which needs
#      Compose v2.20+: this script then says so and fails);
#   3. with --start: dockerd in the background (log in $DOCKERD_LOG) unless `docker info` answers, then
#      wait for `docker info`. Exit status 3 when the engine cannot be started here (the reason is printed).
#
# usage: docker-engine.sh [--start]
set -euo pipefail

COMPOSE_VERSION="${COMPOSE_VERSION:-v2.29.7}"
PLUGIN="${HOME}/.docker/cli-plugins/docker-compose"
DOCKERD_LOG="${DOCKERD_LOG:-/var/log/fgc-dockerd.log}"
start=0
[[ "${1:-}" == --start ]] && start=1

say() { echo "docker-engine: $*" >&2; }

apt_install() {
  if [[ $(id -u) -ne 0 ]]; then
    say "missing $*; run as root or: sudo apt-get install $*"
    return 1
  fi
  say "installing $*"
  export DEBIAN_FRONTEND=noninteractive
  # wait for another apt run instead of failing on its lock
  apt-get -o DPkg::Lock::Timeout=600 update -qq
  apt-get -o DPkg::Lock::Timeout=600 install -y -qq --no-install-recommends "$@" >/dev/null
}

# 1. engine and CLI (a docker CLI elsewhere on PATH is fine: it talks to whatever dockerd runs)
if ! command -v dockerd >/dev/null || ! command -v docker >/dev/null; then
  apt_install docker.io iptables
fi

# 2. Compose v2 as a CLI plugin
compose_ok() { docker compose version >/dev/null 2>&1; }
if ! compose_ok; then
  if [[ ! -x "$PLUGIN" ]] && command -v go >/dev/null; then
    say "building Compose $COMPOSE_VERSION with go install (once; cached in $PLUGIN)"
    gobin=$(mktemp -d)
    if GOBIN="$gobin" GOFLAGS=-mod=mod go install \
      -ldflags "-s -w -X github.com/docker/compose/v2/internal.Version=$COMPOSE_VERSION" \
      "github.com/docker/compose/v2/cmd@$COMPOSE_VERSION" >"$gobin.log" 2>&1; then
      mkdir -p "$(dirname "$PLUGIN")"
      install -m 0755 "$gobin/cmd" "$PLUGIN"
    else
      tail -5 "$gobin.log" >&2
      say "go install of Compose failed"
    fi
    rm -rf "$gobin" "$gobin.log"
  fi
  if ! compose_ok && ! command -v docker-compose >/dev/null; then
    say "falling back to Debian's docker-compose 1.29"
    apt_install docker-compose || true
  fi
fi
if compose_ok; then
  say "compose: $(docker compose version --short 2>/dev/null || docker compose version)"
elif command -v docker-compose >/dev/null; then
  say "compose: $(docker-compose version --short) (fallback)"
  # deploy/compose.yaml uses Compose v2.20+ (top-level name, depends_on.required): say so rather than fail later
  if ! docker-compose -f "$(dirname "$0")/../compose.yaml" --profile sim config -q 2>/dev/null; then
    say "docker-compose $(docker-compose version --short) cannot read deploy/compose.yaml (it needs Compose v2.20 or later)"
    exit 1
  fi
else
  say "no Compose CLI available"
  exit 1
fi

# 3. the engine
if ((start)); then
  if ! docker info >/dev/null 2>&1; then
    if [[ $(id -u) -ne 0 ]]; then
      say "no Docker engine answers and starting dockerd needs root"
      exit 3
    fi
    say "starting dockerd (log: $DOCKERD_LOG)"
    mkdir -p "$(dirname "$DOCKERD_LOG")"
    setsid nohup dockerd >>"$DOCKERD_LOG" 2>&1 </dev/null &
    for _ in $(seq 60); do
      docker info >/dev/null 2>&1 && break
      sleep 1
    done
    if ! docker info >/dev/null 2>&1; then
      say "dockerd did not come up within 60 s; the end of its log:"
      tail -15 "$DOCKERD_LOG" >&2
      exit 3
    fi
  fi
  say "engine: $(docker info -f '{{.ServerVersion}} ({{.Driver}}, cgroup v{{.CgroupVersion}})')"
fi
