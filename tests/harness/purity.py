"""Which modules are pure, said once: a module-level `__pure__ = True` in the module itself.

The strict-mypy list of pyproject.toml ([[tool.mypy.overrides]] with disallow_untyped_defs) is derived
from those markers: fgc_common, fgc_contracts and fgc_testing as a whole, and every module marked pure.
`make lint` runs the check; `python -m tests.harness.purity --write` rewrites the list after a module gains
or loses its marker.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SERVICES = REPO / "services"
PYPROJECT = REPO / "pyproject.toml"
# the shared runtime and the packages beside it (the contract tooling, the test double): strict whether pure or not
ALWAYS_STRICT_PACKAGES = ("fgc_common", "fgc_contracts", "fgc_testing")
ALWAYS_STRICT = tuple(name for p in ALWAYS_STRICT_PACKAGES for name in (p, p + ".*"))
BEGIN, END = "# BEGIN strict modules (python -m tests.harness.purity --write)", "# END strict modules"


def module_name(path: Path) -> str:
    parts = path.relative_to(SERVICES).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_marked_pure(path: Path) -> bool:
    for node in ast.parse(path.read_text()).body:
        if (
            isinstance(node, ast.Assign)
            and [getattr(t, "id", None) for t in node.targets] == ["__pure__"]
            and isinstance(node.value, ast.Constant)
            and node.value.value is True
        ):
            return True
    return False


def pure_modules() -> list[str]:
    return sorted(module_name(p) for p in SERVICES.rglob("*.py") if "generated" not in p.parts and is_marked_pure(p))


def strict_modules() -> list[str]:
    """What the strict override must list: the always-strict packages, then every pure module outside them."""
    return [*ALWAYS_STRICT, *(m for m in pure_modules() if m.split(".")[0] not in ALWAYS_STRICT_PACKAGES)]


def configured_strict() -> list[str]:
    """The module list of pyproject.toml's strict mypy override."""
    with open(PYPROJECT, "rb") as f:
        overrides = tomllib.load(f)["tool"]["mypy"]["overrides"]
    strict = [o for o in overrides if o.get("disallow_untyped_defs")]
    if len(strict) != 1:
        raise ValueError(f"{PYPROJECT}: want one strict [[tool.mypy.overrides]], found {len(strict)}")
    return list(strict[0]["module"])


def render(modules: list[str]) -> str:
    lines, line = [], "  "
    for m in modules:
        item = f'"{m}", '
        if len(line) + len(item) > 110:
            lines.append(line.rstrip())
            line = "  "
        line += item
    lines.append(line.rstrip())
    return "\n".join([BEGIN, "module = [", *lines, "]", END])


def write() -> bool:
    text = PYPROJECT.read_text()
    block = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not block.search(text):
        raise ValueError(f"{PYPROJECT}: no '{BEGIN}' ... '{END}' block in the strict override")
    new = block.sub(lambda _: render(strict_modules()), text)
    changed = new != text
    PYPROJECT.write_text(new)
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite pyproject.toml's strict list from the markers")
    args = ap.parse_args(argv)
    if args.write:
        print("pyproject.toml: strict list " + ("rewritten" if write() else "already current"))
        return 0
    want, have = strict_modules(), configured_strict()
    if want != have:
        print("pyproject.toml's strict mypy list disagrees with the __pure__ markers:", file=sys.stderr)
        print(f"  marked pure, not strict: {sorted(set(want) - set(have))}", file=sys.stderr)
        print(f"  strict, not marked pure: {sorted(set(have) - set(want))}", file=sys.stderr)
        print("  (python -m tests.harness.purity --write)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
