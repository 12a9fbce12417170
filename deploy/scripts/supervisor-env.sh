# shellcheck shell=bash
# Sourced by run.sh and ctl.sh: the environment deploy/supervisor/supervisord.conf expands.
# Expects the checkout as the current directory.
export FGC_ROOT=$PWD
export FGC_CONFIG=${FGC_CONFIG:-config/sim.toml}
export FGC_RUN_DIR=${FGC_RUN_DIR:-$PWD/run}
export FGC_PYTHON=${FGC_PYTHON:-$PWD/.venv/bin/python}
FGC_USER=$(id -un)
export FGC_USER
# the OS user of each program (supervisord.conf's user=): whoever runs make run, unless run.sh (as
# root) gave every program its own and wrote that, with the paths it moved, to program-users.env
# (docs/security.md, "OS users")
SUPERVISOR_CONF=$FGC_ROOT/deploy/supervisor/supervisord.conf
while read -r program; do # the roster, as generated
  export "FGC_USER_${program^^}=$FGC_USER"
done < <(sed -n 's/^\[program:\(.*\)\]$/\1/p' "$SUPERVISOR_CONF")
USERS_ENV=$FGC_RUN_DIR/program-users.env
# shellcheck source=/dev/null
[[ -f $USERS_ENV ]] && source "$USERS_ENV"
# the simulators (motor_sim, cameras) start only for a config that has a [motor_sim] table: the
# simulation does, a real rig's does not
FGC_SIMULATE=$("$FGC_PYTHON" -c 'import sys, tomllib
try:
    print(str("motor_sim" in tomllib.load(open(sys.argv[1], "rb"))).lower())
except (OSError, ValueError):
    print("true")  # the services will say what is wrong with the file' "$FGC_CONFIG" 2>/dev/null || echo true)
export FGC_SIMULATE
# the uplink to a site starts only for a config with an [uplink] table (docs/fleet.md)
FGC_UPLINK=$("$FGC_PYTHON" -c 'import sys, tomllib
try:
    print(str("uplink" in tomllib.load(open(sys.argv[1], "rb"))).lower())
except (OSError, ValueError):
    print("false")' "$FGC_CONFIG" 2>/dev/null || echo false)
export FGC_UPLINK
mkdir -p "$FGC_RUN_DIR/logs"
# the control socket's password: the socket is 0700 already, this keeps supervisord from warning
secret_file=$FGC_RUN_DIR/supervisor.secret
if [[ ! -s $secret_file ]]; then
  # whole, and made once even when run.sh and ctl.sh start at the same moment (ln fails if it exists)
  tmp_secret=$(umask 077 && mktemp "$secret_file.XXXXXX")
  od -An -N16 -tx1 /dev/urandom | tr -d ' \n' >"$tmp_secret"
  ln "$tmp_secret" "$secret_file" 2>/dev/null || true
  rm -f "$tmp_secret"
fi
FGC_SUPERVISOR_SECRET=$(cat "$secret_file")
export FGC_SUPERVISOR_SECRET
# shellcheck disable=SC2034  # both are read by the scripts that source this file
SUPERVISOR_BIN=${FGC_PYTHON%/python}
