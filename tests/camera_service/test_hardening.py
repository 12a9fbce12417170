"""The release build of the camera-service carries the hardening of services/camera_service/CMakeLists.txt.

Read from the binary `make build` made (RelWithDebInfo, what `make run`, the systemd units and the image
run), with binutils' readelf: a position-independent executable, full RELRO (the GNU_RELRO segment and
BIND_NOW: every symbol bound at start, the GOT then read-only), stack canaries (`__stack_chk_fail`
imported) and fortified libc calls (`__*_chk` imported: _FORTIFY_SOURCE turned a call whose buffer size
the compiler knows into its checked variant).
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from tests.fixtures.broker import REPO

BUILD = REPO / "build" / "camera_service"
# the release binary itself, not FGC_CAMERA_SERVICE_BIN (which may name a sanitizer build)
BINARY = BUILD / "fgc-camera-service"


@pytest.fixture(scope="module")
def readelf() -> dict[str, str]:
    if not BINARY.exists():
        pytest.skip(f"{BINARY} not built (make build)")
    tool = shutil.which("readelf")
    if tool is None:
        pytest.skip("readelf not installed (binutils, a dependency of g++)")
    cache = (BUILD / "CMakeCache.txt").read_text()
    build_type = re.search(r"^CMAKE_BUILD_TYPE:\w+=(.*)$", cache, re.M)
    assert build_type and build_type.group(1) in ("Release", "RelWithDebInfo"), (
        f"{BUILD} is not a release build ({build_type and build_type.group(1)}): make build configures one"
    )

    def run(*args: str) -> str:
        return subprocess.run([tool, "-W", *args, str(BINARY)], capture_output=True, text=True, check=True).stdout

    return {"header": run("-h"), "dynamic": run("-d"), "segments": run("-l"), "symbols": run("--dyn-syms")}


def test_position_independent_executable(readelf):
    assert re.search(r"Type:\s+DYN", readelf["header"]), readelf["header"]
    assert re.search(r"\(FLAGS_1\).*\bPIE\b", readelf["dynamic"]), "no PIE in FLAGS_1"


def test_full_relro(readelf):
    assert "GNU_RELRO" in readelf["segments"], "no GNU_RELRO segment (-Wl,-z,relro)"
    bind_now = re.search(r"\(FLAGS\).*\bBIND_NOW\b", readelf["dynamic"]) or re.search(
        r"\(FLAGS_1\).*\bNOW\b", readelf["dynamic"]
    )
    assert bind_now, "symbols bound lazily: no BIND_NOW (-Wl,-z,now), the GOT stays writable"


def imported(symbols: str) -> set[str]:
    """Names of the undefined (imported) dynamic symbols, without their version suffix."""
    names = set()
    for line in symbols.splitlines():
        fields = line.split()
        if len(fields) >= 8 and fields[6] == "UND":
            names.add(fields[7].split("@")[0])
    return names


def test_stack_protector(readelf):
    assert "__stack_chk_fail" in imported(readelf["symbols"]), "no stack canaries (-fstack-protector-strong)"


def test_fortified_libc_calls(readelf):
    names = imported(readelf["symbols"]) - {"__stack_chk_fail"}
    checked = sorted(s for s in names if re.fullmatch(r"__\w+_chk", s))
    assert checked, "no fortified libc call imported (-D_FORTIFY_SOURCE=2 with optimisation)"
