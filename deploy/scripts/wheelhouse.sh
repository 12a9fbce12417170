#!/usr/bin/env bash
# Purpose: build the wheelhouse the Python image installs from (a Docker build reaches apt, not PyPI):
# `pip wheel` of the project's runtime dependencies, pinned to the versions the venv was tested with,
# with the same Python minor version as the image's python3 (Debian 12: 3.11). Reused while the inputs
# are unchanged, so it needs the network only when a dependency changes (air-gapped sites copy the
# directory over; docs/deploy.md).
#
# usage: wheelhouse.sh [DIR]   (default build/wheelhouse)
set -euo pipefail
cd "$(dirname "$0")/../.."

dir="${1:-build/wheelhouse}"
py=.venv/bin/python
image_minor=3.11  # python3 of Debian 12, the image's base
[[ -x $py ]] || bash deploy/scripts/setup.sh
have=$($py -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [[ $have != "$image_minor" ]]; then
  echo "wheelhouse: .venv has Python $have; the image's python3 is $image_minor (build the venv with python$image_minor)" >&2
  exit 1
fi

mkdir -p "$dir"
# runtime dependencies from pyproject.toml, constrained to what the venv runs (tests ran against those)
$py - >"$dir/requirements.in" <<'PY'
import tomllib
for dep in tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]:
    print(dep)
PY
.venv/bin/pip freeze --exclude-editable >"$dir/constraints.txt"
want=$(cat "$dir/requirements.in" "$dir/constraints.txt" | sha256sum | cut -d' ' -f1)
if [[ -f $dir/.inputs && $(cat "$dir/.inputs") == "$want" && -f $dir/requirements.txt ]]; then
  echo "wheelhouse: $dir up to date ($(find "$dir" -maxdepth 1 -name '*.whl' | wc -l) wheels), reused"
  exit 0
fi

echo "wheelhouse: pip wheel into $dir"
rm -f "$dir"/*.whl
.venv/bin/pip wheel -q --wheel-dir "$dir" -r "$dir/requirements.in" -c "$dir/constraints.txt"
# exact pins of what the wheelhouse holds: the image installs exactly these, nothing resolved at build time
$py - "$dir" >"$dir/requirements.txt" <<'PY'
import pathlib, sys
for whl in sorted(pathlib.Path(sys.argv[1]).glob("*.whl")):
    name, version = whl.name.split("-")[:2]
    print(f"{name}=={version}")
PY
echo "$want" >"$dir/.inputs"
echo "wheelhouse: $(find "$dir" -maxdepth 1 -name '*.whl' | wc -l) wheels, $(du -sh "$dir" | cut -f1)"
