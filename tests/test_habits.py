"""The test habits, enforced: one wait helper (no hand-written polling loops, no sleep as
synchronisation), one MQTT client (the probe), and only fgc_common.bus talks to paho in services."""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TESTS = REPO / "tests"
HARNESS = REPO / "tests" / "harness"
WAIT_HELPER = HARNESS / "wait.py"


def _lines(root: Path):
    for path in sorted(root.rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            yield path, n, line


# a sleep may stay only where the pause itself is what the test is about, and its comment says so in
# these words; "let the events land" or "give it time" is synchronisation: wait for the evidence instead
SLEEP_IS_THE_TEST = re.compile(r"\b(under test|is the test)\b")


def sleeps_that_synchronise(source: str, where: str) -> list[str]:
    """Every call of a `sleep` (time.sleep, a bare sleep) in the code, not in strings, whose line's comment
    does not say that the pause is under test."""
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    comments = {tok.start[0]: tok.string for tok in tokens if tok.type == tokenize.COMMENT}
    lines = source.splitlines()
    return [
        f"{where}:{tok.start[0]}: {lines[tok.start[0] - 1].strip()}"
        for tok, nxt in zip(tokens, tokens[1:])
        if tok.type == tokenize.NAME
        and tok.string == "sleep"
        and nxt.string == "("
        and not SLEEP_IS_THE_TEST.search(comments.get(tok.start[0], ""))
    ]


def test_a_sleep_in_a_test_is_the_thing_under_test_and_says_so():
    bad = [
        line
        for root in (TESTS,)
        for p in sorted(root.rglob("*.py"))
        if p not in (WAIT_HELPER, Path(__file__))
        for line in sleeps_that_synchronise(p.read_text(), str(p.relative_to(REPO)))
    ]
    assert not bad, "wait for evidence with tests/harness/wait.py instead (or say why the sleep is the test):\n" + (
        "\n".join(bad)
    )


def test_the_sleep_rule_refuses_an_excuse_and_keeps_a_reason():
    source = "\n".join(
        [
            "time.sleep(1.0)  # let the last events land",
            "time.sleep(1.0)",
            "sleep(0.5)  # give the broker a moment",
            "time.sleep(1.0)  # the fault under test: the broker stays dead for a second",
            "time.sleep(0.2)  # the pause is the test: a partial line the next write completes",
            "code = 'time.sleep(60)'  # a child's program, not a pause of the test",
        ]
    )
    assert [v.split(":")[1] for v in sleeps_that_synchronise(source, "x")] == ["1", "2", "3"]


def test_no_hand_written_polling_loops():
    loop = re.compile(r"while .*(time\.monotonic\(\)|deadline)")
    bad = [
        f"{p.relative_to(REPO)}:{n}: {line.strip()}"
        for root in (TESTS,)
        for p, n, line in _lines(root)
        if p not in (WAIT_HELPER, Path(__file__)) and loop.search(line)
    ]
    assert not bad, "use tests/harness/wait.py wait_until:\n" + "\n".join(bad)


def test_one_mqtt_client_in_the_tests_and_one_module_on_paho_in_the_services():
    allowed = {
        HARNESS / "bus_probe.py",  # the probe
        TESTS / "fgc_testing" / "test_fakebus.py",  # compares the bus's topic matching with paho's
        TESTS / "fgc_common" / "test_bus_properties.py",  # holds the bus's lean MQTT v5 properties to paho's
        REPO / "services" / "fgc_common" / "bus.py",
    }
    bad = [
        f"{p.relative_to(REPO)}:{n}"
        for root in (TESTS, REPO / "services")
        for p, n, line in _lines(root)
        if p not in allowed and re.match(r"\s*(import paho|from paho)", line)
    ]
    assert not bad, "paho outside the probe and fgc_common.bus:\n" + "\n".join(bad)


SERVICES = REPO / "services"
# the packages that are no service
PACKAGE_LOG_NAME = {"fgc_common": "common", "fgc_testing": "testing", "fgc_cli": "cli"}


def test_every_module_logs_as_fgc_service_module():
    """Logger names are fgc.<service>.<module> (docs: one log format), so a line says where it is from."""
    bad = []
    for path in sorted(SERVICES.glob("*/*.py")):
        package, module = path.parent.name, path.stem
        if package == "camera_service":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            m = re.search(r'^log = logging\.getLogger\((f?)"([^"]+)"\)', line)
            if not m or m.group(2) == "paho":  # paho's own logger keeps its name
                continue
            want = f"fgc.{PACKAGE_LOG_NAME.get(package, package)}.{module}"
            if m.group(2) != want and not m.group(1):
                bad.append(f"{path.relative_to(REPO)}:{n}: {m.group(2)} (want {want})")
    assert not bad, "\n".join(bad)


def test_every_python_service_has_the_same_shape():
    """service.py (the shell, with build(cfg, bus=None) where it has a bus), config.py, __main__.main(argv)."""
    for name in ("scheduler", "motor_gateway", "motor_sim", "encoder_worker", "recorder"):
        pkg = SERVICES / name
        assert (pkg / "service.py").is_file() and (pkg / "config.py").is_file(), name
        service = (pkg / "service.py").read_text()
        assert re.search(r"^def build\(cfg: ServiceConfig\[\w+\]", service, re.M), name
        uses_bus = "Bus(" in service
        assert uses_bus == (re.search(r"^def build\(.*bus: BusBase \| None = None", service, re.M) is not None), name
        assert "def main(argv: list[str] | None = None) -> int:" in (pkg / "__main__.py").read_text(), name


def test_the_strict_mypy_list_is_fgc_common_and_every_module_marked_pure():
    """pyproject.toml's strict override lists exactly fgc_common and the modules with `__pure__ = True`."""
    from tests.harness import purity

    want, have = purity.strict_modules(), purity.configured_strict()
    assert want == have, (
        f"marked pure, not strict: {sorted(set(want) - set(have))}; "
        f"strict, not marked: {sorted(set(have) - set(want))} (python -m tests.harness.purity --write)"
    )


# The layers of services/ (docs/contributing.md, "Where code lives"): the runtime at the bottom, the contract
# tooling above every service (it renders from their models and tables), the test double beside the
# runtime for tests and benchmarks only. A package missing from this table is a service.
RUNTIME, TOOLING, TEST_DOUBLE = "fgc_common", "fgc_contracts", "fgc_testing"
FIRST_PARTY = {p.name for p in SERVICES.iterdir() if (p / "__init__.py").is_file()}


def imported_packages(source: str) -> set[str]:
    """The top-level package of every absolute import in the source (those inside functions too), and of
    every importlib.import_module("...") with a literal name: a climb written as a string is still one."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            out.add(node.args[0].value.split(".")[0])
    return out


def layer_violations(package: str, imports: set[str], first_party: set[str]) -> list[str]:
    """What a module of `package` may not import, by the layer it is in."""
    ours = imports & first_party - {package}
    if package == RUNTIME:  # the bottom: nothing of ours
        return sorted(ours)
    if package == TEST_DOUBLE:  # the runtime only
        return sorted(ours - {RUNTIME})
    if package == TOOLING:  # above the services, never on the test double
        return sorted(ours & {TEST_DOUBLE})
    return sorted(ours & {TOOLING, TEST_DOUBLE})  # a service: the runtime and other services


def test_the_runtime_is_at_the_bottom_and_no_service_imports_the_tooling_or_the_test_double():
    first_party = FIRST_PARTY | {TOOLING, TEST_DOUBLE}
    bad = []
    for path in sorted(SERVICES.rglob("*.py")):
        package = path.relative_to(SERVICES).parts[0]
        wrong = layer_violations(package, imported_packages(path.read_text()), first_party)
        if wrong and "generated" not in path.parts:
            bad.append(f"{path.relative_to(REPO)}: imports {', '.join(wrong)}")
    assert not bad, "an import that climbs a layer (tests/test_habits.py, layer_violations):\n" + "\n".join(bad)


def test_the_layer_rule_refuses_each_climb():
    first_party = {RUNTIME, TOOLING, TEST_DOUBLE, "scheduler", "uplink"}
    source = "\n".join(
        [
            "import fgc_common.bus",
            "from fgc_testing.fakebus import FakeBus",
            "def f():",
            "    from fgc_contracts import codegen",
            "    return importlib.import_module('scheduler.transitions')",
        ]
    )
    imports = imported_packages(source)
    assert imports == {"fgc_common", "fgc_testing", "fgc_contracts", "scheduler"}
    assert layer_violations(RUNTIME, imports, first_party) == ["fgc_contracts", "fgc_testing", "scheduler"]
    assert layer_violations(TEST_DOUBLE, imports, first_party) == ["fgc_contracts", "scheduler"]
    assert layer_violations(TOOLING, imports, first_party) == ["fgc_testing"]
    assert layer_violations("uplink", imports, first_party) == ["fgc_contracts", "fgc_testing"]
    assert layer_violations("uplink", {"fgc_common", "scheduler", "paho"}, first_party) == []


def module_imports(path: Path) -> set[str]:
    """The first-party modules a file of services/ imports (relative ones resolved; those inside functions
    and under TYPE_CHECKING too: a circle for an annotation is still a circle)."""
    package = path.relative_to(SERVICES).with_suffix("").parts[:-1]  # of an __init__.py: its own package
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)  # `from pkg import module`
    return {m for m in out if m.split(".")[0] in FIRST_PARTY}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected set of two or more nodes (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_package_and_no_module_imports_back():
    modules: dict[str, set[str]] = {}
    for path in sorted(SERVICES.rglob("*.py")):
        if "generated" in path.parts:
            continue
        name = ".".join(path.relative_to(SERVICES).with_suffix("").parts).removesuffix(".__init__")
        modules[name] = module_imports(path)
    graph = {
        m: {i for i in imps if i in modules and i != m and not m.startswith(i + ".")} for m, imps in modules.items()
    }
    packages: dict[str, set[str]] = {}
    for m, imps in graph.items():
        packages.setdefault(m.split(".")[0], set()).update(i.split(".")[0] for i in imps)
    packages = {p: imps - {p} for p, imps in packages.items()}
    assert not _cycles(packages), f"packages that import each other: {_cycles(packages)}"
    assert not _cycles(graph), f"modules that import each other (docs/contributing.md): {_cycles(graph)}"


def test_the_circle_finder_finds_a_circle_of_an_annotation_and_a_climb_back():
    assert _cycles({"a.app": {"a.service"}, "a.service": {"a.app"}, "b": {"a.app"}}) == [["a.app", "a.service"]]
    assert _cycles({"site": {"dash"}, "dash": {"base"}, "base": {"site"}}) == [["base", "dash", "site"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


RUN_MODULE = re.compile(r"(?i:python)\"?\s+-m\s+([A-Za-z_][\w.]*)")


def test_what_deploy_runs_with_python_m_is_a_runtime_or_service_module_that_exists():
    """deploy/ (its scripts, units, supervisord.conf, images) runs in installed trees and images, which leave
    the tooling and the test double out: a `python -m` there names a module that is there."""
    seen, bad = set(), []
    for path in sorted((REPO / "deploy").rglob("*")):
        if not path.is_file() or path.suffix in (".png", ".md"):
            continue
        for mod in RUN_MODULE.findall(path.read_text(errors="replace")):
            seen.add(mod)
            where = SERVICES.joinpath(*mod.split("."))
            exists = where.with_suffix(".py").is_file() or (where / "__main__.py").is_file()
            if mod.split(".")[0] in FIRST_PARTY and (not exists or mod.split(".")[0] in (TOOLING, TEST_DOUBLE)):
                bad.append(f"{path.relative_to(REPO)}: python -m {mod}")
    assert {"fgc_common.confinement", "fgc_common.provision"} <= seen  # what run.sh and the broker unit run
    assert not bad, "deploy/ runs a module an installed tree or an image lacks:\n" + "\n".join(bad)
