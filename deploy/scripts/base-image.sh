#!/usr/bin/env bash
# Purpose: build the Debian 12 base image every fgc image starts FROM, without pulling from any registry:
# debootstrap --variant=minbase bookworm into a temporary rootfs, then `docker import`. Reused when the
# tag exists already (FORCE=1 rebuilds it). The apt mirror is the one this machine uses (or $FGC_APT_MIRROR,
# e.g. a local mirror on an air-gapped site).
#
# usage: base-image.sh [TAG]   (default $FGC_BASE_IMAGE or fgc/debian:bookworm)
set -euo pipefail

tag="${1:-${FGC_BASE_IMAGE:-fgc/debian:bookworm}}"
if [[ "${FORCE:-0}" != 1 ]] && docker image inspect "$tag" >/dev/null 2>&1; then
  echo "base-image: $tag present ($(docker image inspect -f '{{.Created}}' "$tag")), reused"
  exit 0
fi
if [[ $(id -u) -ne 0 ]]; then
  echo "base-image: debootstrap needs root" >&2
  exit 1
fi
command -v debootstrap >/dev/null || {
  DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 install -y -qq --no-install-recommends \
    debootstrap >/dev/null
}

# The mirror apt takes bookworm's main suite from (one-line or deb822 format), so the image installs
# packages from where this machine does.
apt_mirror() {
  local uri
  # one-line: deb [options] URI SUITE COMPONENTS...
  uri=$(grep -hsE '^\s*deb\s' /etc/apt/sources.list /etc/apt/sources.list.d/*.list |
    sed -E 's/\[[^]]*\]//' | awk '$3 == "bookworm" {print $2; exit}')
  if [[ -z "$uri" ]]; then
    # deb822: a stanza whose Suites has bookworm
    uri=$(awk 'BEGIN {RS = ""} /(^|\n)Suites:[^\n]*[ \t]bookworm([ \t]|\n|$)/ {
            if (match($0, /URIs:[ \t]*[^ \t\n]+/)) {split(substr($0, RSTART, RLENGTH), a, /[ \t]+/); print a[2]; exit}
          }' /etc/apt/sources.list.d/*.sources 2>/dev/null || true)
  fi
  echo "${uri:-http://deb.debian.org/debian}"
}
mirror="${FGC_APT_MIRROR:-$(apt_mirror)}"
security="${FGC_APT_SECURITY_MIRROR:-${mirror%/debian}/debian-security}"

root=$(mktemp -d /var/tmp/fgc-rootfs.XXXXXX)
trap 'rm -rf "$root"' EXIT
echo "base-image: debootstrap bookworm from $mirror (about a minute)"
start=$SECONDS
debootstrap --variant=minbase bookworm "$root" "$mirror" >"$root.log" 2>&1 || {
  tail -20 "$root.log" >&2
  exit 1
}
rm -f "$root.log"

# Slim and container-friendly: no docs, man pages or locales from later installs, no recommends,
# apt lists dropped after every install, the security suite enabled.
cat >"$root/etc/apt/sources.list" <<SOURCES
deb $mirror bookworm main
deb $mirror bookworm-updates main
deb $security bookworm-security main
SOURCES
cat >"$root/etc/dpkg/dpkg.cfg.d/01-fgc-slim" <<'SLIM'
path-exclude=/usr/share/doc/*
path-include=/usr/share/doc/*/copyright
path-exclude=/usr/share/man/*
path-exclude=/usr/share/info/*
path-exclude=/usr/share/locale/*
path-exclude=/usr/share/lintian/*
SLIM
cat >"$root/etc/apt/apt.conf.d/01-fgc" <<'APT'
APT::Install-Recommends "false";
APT::Install-Suggests "false";
Acquire::Languages "none";
DPkg::Post-Invoke { "rm -rf /var/cache/apt/archives/*.deb /var/cache/apt/*.bin || true"; };
APT
rm -rf "$root"/usr/share/doc/* "$root"/usr/share/man/* "$root"/usr/share/locale/* "$root"/usr/share/info/*
rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/* "$root"/var/log/* "$root"/tmp/*
# services must not be started by package scripts inside a build
printf '#!/bin/sh\nexit 101\n' >"$root/usr/sbin/policy-rc.d"
chmod 755 "$root/usr/sbin/policy-rc.d"
: >"$root/etc/machine-id"

tar --numeric-owner -C "$root" -c . |
  docker import --change 'CMD ["/bin/bash"]' --change 'ENV LANG=C.UTF-8' \
    --message "debootstrap --variant=minbase bookworm $mirror" - "$tag" >/dev/null
echo "base-image: $tag built in $((SECONDS - start)) s ($(docker image inspect -f '{{.Size}}' "$tag" | numfmt --to=iec))"
