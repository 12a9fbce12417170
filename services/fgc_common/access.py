"""Who may publish and read what on the bus: roles and users derived from the event registry (pure).

The broker's ACL file, the role table in docs/security.md and the tests that walk the ACL against a
real Mosquitto all come from here, and this module takes every channel's publishers and subscribers
from `registry.EVENTS`, so a new event type gets its access rules with no second list to keep:

- a service publishes the channels the registry names it a publisher of; a `"*"` channel (status,
  error) only on its own topic (`fgc/<rig>/<service>/status`) or the shared one (`fgc/<rig>/error`);
- a service reads the channels the registry names it a subscriber of; the recorder, the dashboard,
  the operator and the viewer read everything;
- `operator` publishes what the registry gives "operator" (control/set) and, as a consumer of
  control/result, the shared error channel; `viewer` publishes nothing;
- `replay` (`fgc recorder replay`) re-publishes recorded events; by default only under `replay/#`, a
  prefix no service reads (`--prefix replay/`), so a replay can be watched but never drives the rig.
  Writing onto rig topics (another rig name, or the live rig on purpose) is granted per rig file
  (`[mosquitto] replay_topics`); it reads nothing.

Topics are written with `+` for the rig: one broker serves one rig, and the same file fits every rig name.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from . import registry
from .registry import EventKind

__pure__ = True  # no I/O, unit-tested without a broker; strict mypy (tests/harness/purity.py)

ANY_RIG = "+"
# every broker user of a rig that is a service (the dashboard is one too: it announces its own status),
# from the registry's roster
SERVICES = registry.BUS_SERVICES
# roles that read every channel (the registry lists only the services that act on a channel)
READ_ALL = frozenset({*(s.name for s in registry.SERVICES if s.reads_all), "operator", "viewer"})
# one user per replica: <role>_<instance> (fgc_common.credentials.claim_slot)
SCALED = frozenset(s.name for s in registry.SERVICES if s.scaled)
PEOPLE = ("operator", "viewer")  # the roles of people (the only ones the TLS listener admits)
REPLAY_DEFAULT = ("replay/#",)  # where `fgc recorder replay --prefix replay/` lands; no service reads it


@dataclass(frozen=True)
class Role:
    name: str
    summary: str
    service: bool = False  # a service: also publishes its own status and the shared error channel ("*")
    writes_all: bool = False  # publishes raw recorded payloads, only on `extra_write` (the replay role)
    extra_write: tuple[str, ...] = ()  # topic filters it may publish to beyond its channels
    reports_errors: bool = False  # a consumer that is no service (the CLI): it may publish fgc.error

    @property
    def reads_all(self) -> bool:
        return self.name in READ_ALL

    def publishes(self, kind: EventKind) -> bool:
        """Whether it may publish `kind` on the rig's own topics (replay: only if granted fgc/+/#)."""
        if self.writes_all:
            return registry.rig_filter(ANY_RIG) in self.extra_write
        if self.name in kind.publishers or (self.service and "*" in kind.publishers):
            return True
        return self.reports_errors and kind.type == registry.EventType.ERROR

    def reads(self, kind: EventKind) -> bool:
        return self.reads_all or self.name in kind.subscribers

    def write_topics(self, user: str) -> list[str]:
        """The topic filters `user` (of this role) may publish to."""
        if self.writes_all:
            return list(self.extra_write)
        return _unique([*(_topic(k, own=user) for k in registry.EVENTS if self.publishes(k)), *self.extra_write])

    def read_topics(self, user: str) -> list[str]:
        if self.reads_all:
            return [registry.rig_filter(ANY_RIG)]
        return _unique(_topic(k) for k in registry.EVENTS if self.reads(k))


def _topic(kind: EventKind, own: str | None = None) -> str:
    """The kind's topic with `+` for the rig and every parameter; a "*" channel keyed by service gets `own`."""
    params = dict.fromkeys(kind.params, "+")
    if own is not None and "*" in kind.publishers and "service" in params:
        params["service"] = own
    return kind.topic.format(rig=ANY_RIG, **params)


def _unique(items: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(items))


ROLES: dict[str, Role] = {
    "motor_gateway": Role("motor_gateway", "the serial link to the motor firmware", service=True),
    "scheduler": Role("scheduler", "commands motors and cameras; the capture state machine", service=True),
    "camera_service": Role("camera_service", "the GigE Vision cameras: frames and camera status", service=True),
    "encoder_worker": Role("encoder_worker", "JPEG XL encoding; one user per replica", service=True),
    "recorder": Role("recorder", "the event store: reads everything, publishes only its own events", service=True),
    "dashboard": Role("dashboard", "the dashboard's reading connection: viewer rights + its own status", service=True),
    "uplink": Role("uplink", "ships the rig's store and images to the site; its state and uploads", service=True),
    # `fgc control` validates the result it gets like every consumer, so it may report bad input
    "operator": Role(
        "operator",
        "people steering the rig: control requests (and errors about answers), reads everything",
        reports_errors=True,
    ),
    "viewer": Role("viewer", "read-only: tracing, dashboards, monitoring"),
    "replay": Role(
        "replay",
        "`fgc recorder replay`: re-publishes recorded events, by default only under replay/#",
        writes_all=True,
        extra_write=REPLAY_DEFAULT,
    ),
}


def replay_role(topics: Iterable[str] = REPLAY_DEFAULT) -> Role:
    """The replay role granted `topics` (`[mosquitto] replay_topics`)."""
    return Role(ROLES["replay"].name, ROLES["replay"].summary, writes_all=True, extra_write=tuple(topics))


def users(
    operators: Iterable[str] = ("operator",),
    viewers: Iterable[str] = ("viewer",),
    instances: Mapping[str, Iterable[str]] | None = None,
    replay_topics: Iterable[str] = REPLAY_DEFAULT,
) -> dict[str, Role]:
    """Every broker user of a rig and its role. `instances`: the replicas of each scaled service
    (default encoder_worker 0..3), each its own user `<role>_<instance>`."""
    out: dict[str, Role] = {}
    for name in SERVICES:
        for user in service_users(name, instances):
            out[user] = ROLES[name]
        for user, role in registry.service(name).extra_users:  # the dashboard's control connection
            out[user] = ROLES[role]
    out["replay"] = replay_role(replay_topics)
    for name in operators:
        out[name] = ROLES["operator"]
    for name in viewers:
        out[name] = ROLES["viewer"]
    return out


DEFAULT_INSTANCES = ("0", "1", "2", "3")


def service_users(name: str, instances: Mapping[str, Iterable[str]] | None = None) -> list[str]:
    """The broker users that are the service `name` itself (a scaled one: one per replica)."""
    if name not in SCALED:
        return [name]
    got = DEFAULT_INSTANCES if instances is None else instances.get(name, ())
    return [f"{name}_{inst}" for inst in got]


def process_users(name: str, instances: Mapping[str, Iterable[str]] | None = None) -> list[str]:
    """Every broker user whose password the process `name` needs: its own and its extra connections."""
    svc = registry.service(name)
    if not svc.bus_user:
        return []
    return [*service_users(name, instances), *(u for u, _ in svc.extra_users)]


@dataclass(frozen=True)
class Grant:
    """Raw ACL lines for one user, for users that are no role of the rig (the tests' probe)."""

    write: tuple[str, ...] = ()
    read: tuple[str, ...] = ()
    readwrite: tuple[str, ...] = ()


def render_acl(rig_users: Mapping[str, Role], extra: Mapping[str, Grant] | None = None) -> str:
    """The Mosquitto acl_file: one `user` block each. Nothing is granted to a user without a block,
    and anonymous clients are refused before the ACL is consulted (allow_anonymous false)."""
    lines = [
        "# Generated from services/fgc_common/access.py (the event registry's publishers and subscribers):",
        "# do not edit by hand; `make credentials` rewrites it. docs/security.md explains the roles.",
    ]
    for user, role in rig_users.items():
        lines += ["", f"# {user}: role {role.name} ({role.summary})", f"user {user}"]
        lines += [f"topic write {t}" for t in role.write_topics(user)]
        lines += [f"topic read {t}" for t in role.read_topics(user)]
    for user, grant in (extra or {}).items():
        lines += ["", f"user {user}"]
        for access, topics in (("write", grant.write), ("read", grant.read), ("readwrite", grant.readwrite)):
            lines += [f"topic {access} {t}" for t in topics]
    return "\n".join(lines) + "\n"


def example_user(role: str) -> str:
    """A user of `role` in the default set (for the docs and the tests)."""
    if role in SCALED:
        return f"{role}_0"
    return role


def render_role_table() -> str:
    """docs/security.md's table: every event type against every role (P publish, P* own topic only, R read)."""
    roles = list(ROLES.values())
    head = "| event type | topic | " + " | ".join(f"`{r.name}`" for r in roles) + " |"
    rule = "|---|---|" + "---|" * len(roles)
    rows = []
    for k in registry.EVENTS:
        cells = []
        for r in roles:
            own = r.publishes(k) and not r.writes_all and "*" in k.publishers and "service" in k.params
            cell = ("P*" if own else "P") if r.publishes(k) else ""
            cell += (" " if cell else "") + ("R" if r.reads(k) else "")
            cells.append(cell.strip() or "·")
        rows.append(f"| `{k.type}` | `{k.topic}` | " + " | ".join(cells) + " |")
    legend = (
        "P: may publish · P*: only on its own topic (`{service}` = its user) · R: may read · ·: neither. "
        "`replay` publishes only under `replay/#` unless `[mosquitto] replay_topics` grants it more."
    )
    users_head = "| user | role |\n|---|---|"
    users_rows = [f"| `{u}` | `{r.name}` |" for u, r in users().items()]
    return "\n".join([head, rule, *rows, "", legend, "", users_head, *users_rows]) + "\n"
