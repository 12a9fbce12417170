#!/usr/bin/env bash
# Installs fgc on a rig computer without Docker, as systemd units (docs/deploy.md), or removes it.
#
#   install.sh render OUTDIR   render the unit files, the shared drop-in, targets, sysusers and tmpfiles
#                              files into OUTDIR (no root)
#   install.sh install         as root: the tree in PREFIX with its venv, one system user a program,
#                              the directories, every password and the certificates (root-only), the
#                              units; daemon-reload; enable fgc.target (SIM=1: fgc-sim.target)
#   install.sh uninstall       as root: stop, disable and remove the units and PREFIX; keeps the
#                              config, the data, the event store, the credentials and the users
#
# Settings (environment; make install-systemd passes them): PREFIX=/opt/fgc, CONFIG=/etc/fgc/rig.toml,
# DATA_ROOT=/srv/fgc (where [encoder_worker] output_dir lives), SIM=0, UNIT_DIR=/etc/systemd/system,
# PYTHON=/usr/bin/python3 (the venv's interpreter: one every fgc-* user can run), CAMERA_NET=any (what
# the camera-service may reach besides loopback: the camera network, e.g. 192.168.10.0/24),
# REMOTE_NET=any (the field LAN the broker's TLS listener and the dashboard serve), SITE_NET=any (the
# site the uplink ships to, when the config has an [uplink] table: docs/fleet.md).
# The units, users and files come from services/fgc_common/registry.py (make generate).
set -euo pipefail
cd "$(dirname "$0")/../.."
PREFIX=${PREFIX:-/opt/fgc}
CONFIG=${CONFIG:-/etc/fgc/rig.toml}
DATA_ROOT=${DATA_ROOT:-/srv/fgc}
CAMERA_NET=${CAMERA_NET:-any}
REMOTE_NET=${REMOTE_NET:-any}
SITE_NET=${SITE_NET:-any}
SIM=${SIM:-0}
UNIT_DIR=${UNIT_DIR:-/etc/systemd/system}
PYTHON=${PYTHON:-/usr/bin/python3}
TEMPLATES=deploy/systemd
SYSUSERS=/etc/sysusers.d/fgc.conf
TMPFILES=/etc/tmpfiles.d/fgc.conf
DROPIN=fgc-.service.d  # applies to every fgc-*.service: the shared hardening
CREDENTIALS=/var/lib/fgc/credentials
TLS=/var/lib/fgc/tls

render_one() {
  sed -e "s|@PREFIX@|$PREFIX|g" -e "s|@CONFIG@|$CONFIG|g" -e "s|@DATA_ROOT@|$DATA_ROOT|g" \
    -e "s|@CAMERA_NET@|$CAMERA_NET|g" -e "s|@REMOTE_NET@|$REMOTE_NET|g" -e "s|@SITE_NET@|$SITE_NET|g" "$TEMPLATES/$1"
}

render() {
  local out=$1 src
  mkdir -p "$out/$DROPIN"
  for src in "$TEMPLATES"/*.in "$TEMPLATES/$DROPIN"/*.in; do
    src=${src#"$TEMPLATES"/}
    render_one "$src" > "$out/${src%.in}"
  done
}

units() { (cd "$TEMPLATES" && printf '%s\n' fgc*.service.in fgc*.target.in | sed 's/\.in$//'); }

# every password (made once, kept), the passwd/acl files and the certificates, in root-only stores;
# the broker unit does the same at each start (and renews the certificates), this is for the first one
provision() {
  FGC_CONFIG=$CONFIG FGC_BROKER__CREDENTIALS_DIR=$CREDENTIALS FGC_MOSQUITTO__TLS_DIR=$TLS \
    FGC_MOSQUITTO__DIR=/var/lib/fgc/broker "$PREFIX/.venv/bin/python" -m fgc_common.provision "$@"
}

systemd_running() { [[ -d /run/systemd/system ]]; }

need_root() {
  if [[ $(id -u) -ne 0 ]]; then
    echo "install.sh: $1 needs root (sudo make $1-systemd)" >&2
    exit 1
  fi
}

install_tree() {
  if [[ ! -x build/camera_service/fgc-camera-service ]]; then
    echo "install.sh: build/camera_service/fgc-camera-service missing: run make build first" >&2
    exit 1
  fi
  install -d "$PREFIX"
  # replace the code, keep the venv (pip updates it below)
  for part in services schemas config deploy docs; do
    rm -rf "${PREFIX:?}/$part"
    cp -a "$part" "$PREFIX/$part"
  done
  # the contract tooling and the bus's test double stay in the checkout: nothing a unit starts imports them
  rm -rf "$PREFIX/services/fgc_contracts" "$PREFIX/services/fgc_testing"
  cp -a pyproject.toml README.md "$PREFIX/"
  install -D -m 0755 build/camera_service/fgc-camera-service "$PREFIX/build/camera_service/fgc-camera-service"
  find "$PREFIX" -name __pycache__ -prune -exec rm -rf {} +
  [[ -x $PREFIX/.venv/bin/python ]] || "$PYTHON" -m venv "$PREFIX/.venv"
  # the hash-locked runtime set only (requirements/*.txt of make lock): no test packages, nothing resolved,
  # every file checked against its hash, wheels only (no package's build code runs as root);
  # WHEELHOUSE=DIR (make wheelhouse) installs from that directory, without the network
  local pip=("$PREFIX/.venv/bin/pip" --disable-pip-version-check -q) locked=(--require-hashes --only-binary :all:)
  if [[ -n ${WHEELHOUSE:-} ]]; then locked+=(--no-index --find-links "$WHEELHOUSE"); fi
  "${pip[@]}" install "${locked[@]}" -r requirements/build.txt
  "${pip[@]}" install "${locked[@]}" -r requirements/runtime.txt
  # editable, as in a checkout: fgc_common finds schemas/ beside services/ in PREFIX
  "${pip[@]}" install --no-deps --no-build-isolation -e "$PREFIX"
}

install_all() {
  need_root install
  install_tree
  local tmp
  tmp=$(mktemp -d)
  render "$tmp"
  # one system user a program, the groups they share by, and the directories they share
  install -d "$(dirname "$SYSUSERS")" "$(dirname "$TMPFILES")"
  install -m 0644 "$tmp/fgc.sysusers" "$SYSUSERS"
  systemd-sysusers "$SYSUSERS"
  install -m 0644 "$tmp/fgc.tmpfiles" "$TMPFILES"
  systemd-tmpfiles --create "$TMPFILES"
  install -d -m 0755 "$(dirname "$CONFIG")"
  if [[ ! -f $CONFIG ]]; then
    install -m 0640 -g fgc config/rig.example.toml "$CONFIG"
    echo "install.sh: $CONFIG is a copy of config/rig.example.toml: edit it for this rig"
  fi
  chgrp fgc "$CONFIG" && chmod g+r,o-rwx "$CONFIG"  # every fgc-* user reads it, nobody else
  provision credentials >/dev/null
  provision certs
  for u in $(units); do install -m 0644 "$tmp/$u" "$UNIT_DIR/$u"; done
  install -d "$UNIT_DIR/$DROPIN"
  install -m 0644 "$tmp/$DROPIN/10-hardening.conf" "$UNIT_DIR/$DROPIN/10-hardening.conf"
  rm -rf "$tmp"
  local target=fgc.target
  [[ $SIM == 1 ]] && target=fgc-sim.target
  if systemd_running; then
    systemctl daemon-reload
    systemctl disable --now mosquitto.service 2>/dev/null || true  # it would hold the broker's port
    systemctl enable "$target"
    echo "install.sh: installed; start with: systemctl start $target"
  else
    systemctl disable mosquitto.service 2>/dev/null || true
    systemctl enable "$target" || true
    echo "install.sh: installed; systemd is not running here: enable and start $target once it is"
  fi
}

uninstall_all() {
  need_root uninstall
  if systemd_running; then
    systemctl disable --now fgc-sim.target fgc.target 2>/dev/null || true
    mapfile -t all_units < <(units)
    systemctl stop "${all_units[@]}" 2>/dev/null || true
  else
    systemctl disable fgc-sim.target fgc.target 2>/dev/null || true
  fi
  for u in $(units); do rm -f "$UNIT_DIR/$u"; done
  rm -rf "${UNIT_DIR:?}/$DROPIN"
  systemd_running && systemctl daemon-reload
  rm -rf "${PREFIX:?}"
  rm -f "$SYSUSERS" "$TMPFILES"
  echo "install.sh: removed the units and $PREFIX; kept $CONFIG, /var/lib/fgc, $DATA_ROOT and the fgc-* users"
  echo "install.sh: to remove those too: rm -rf $(dirname "$CONFIG") /var/lib/fgc $DATA_ROOT;" \
    "for u in \$(getent passwd | cut -d: -f1 | grep '^fgc-'); do userdel \$u; done"
}

case "${1:-}" in
  render) render "${2:?usage: install.sh render OUTDIR}" ;;
  install) install_all ;;
  uninstall) uninstall_all ;;
  *)
    sed -n '2,12p' "$0" >&2
    exit 2
    ;;
esac
