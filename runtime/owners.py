"""Who may speak on the bus: the one table of which process publishes each key of the wire
contract, which queryables each process serves and whose liveliness token is whose.

Receivers check a message's `src` against it in every mode (`Node.subscribe(...,
sources=...)`); in secure mode the router's access control enforces it per certificate
identity (`runtime.bus.access_control`), for puts, queryables and their replies, and
liveliness tokens, so a forged `src` gets no further than the router.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from placemate.runtime.tls import OPERATOR_IDENTITY, ROUTER_IDENTITY

SUPERVISOR = ROUTER_IDENTITY
# The operator's tools (`placemate trial`, `pub`, `status`...): in secure mode they present
# the operator's certificate; in open mode their `src` is the tool's name and pid.
OPERATOR = OPERATOR_IDENTITY

# key (under the namespace) -> the processes that put on it
PUBLISHERS: dict[str, tuple[str, ...]] = {
    "kinect/skeleton": ("tracking",),
    "gesture/pointing": ("tracking",),
    "camera/image": ("tracking",),
    "speech/utterance": ("speech",),
    "language/expression": ("speech",),
    "scene": ("planner",),
    "planner/belief": ("planner",),
    "planner/action": ("planner",),
    "arm/command": ("planner",),
    "arm/state": ("arm",),
    # only the operator asks the arm to recover from a fault (`placemate arm recover`)
    "arm/recover": (OPERATOR,),
    # the operator starts and stops trials; the planner re-announces one to late joiners
    "trial/control": ("planner", OPERATOR),
    "trial/event": ("planner",),
}

# queryable (under the namespace) -> the process that answers it; every process also
# answers `stats/<its name>`, and each supervisor `supervisor/status`.
SERVED: dict[str, str] = {
    "scene": "planner",
    "arm/clearance": "arm",
}


def publishers(key: str) -> tuple[str, ...]:
    """The processes whose messages on `key` a receiver accepts."""
    return PUBLISHERS[key]


def stats_queryable(process: str) -> str:
    return f"stats/{process}"


def alive_token(process: str) -> str:
    return f"alive/{process}"


@dataclass(frozen=True)
class Identities:
    """The certificate names of a deploy file: its processes and each host's supervisor."""

    processes: tuple[str, ...] = ()
    supervisors: tuple[str, ...] = (SUPERVISOR,)

    @classmethod
    def of(cls, processes: Iterable[str], hosts: Iterable[str]) -> Identities:
        return cls(tuple(processes), (SUPERVISOR, *sorted({f"{SUPERVISOR}-{h}" for h in hosts if h})))


Grants = dict[str, dict[str, tuple[str, ...]]]


def grants(ids: Identities, writers: Mapping[str, tuple[str, ...]] | None = None) -> Grants:
    """What each identity may send into the router, by kind: `put` keys, `serve`
    queryables (declare and reply) and `alive` tokens, all under the namespace. `writers`
    replaces the publishers of the keys it lists (`bus.writers`)."""
    publishing = {**PUBLISHERS, **(writers or {})}
    out: Grants = {}
    for name in sorted({*ids.processes, *ids.supervisors, OPERATOR}):
        put = tuple(k for k, who in publishing.items() if name in who)
        serve = [q for q, who in SERVED.items() if who == name]
        if name in ids.supervisors:
            serve.append("supervisor/status")
        alive: tuple[str, ...] = ()
        if name != OPERATOR:
            serve.append(stats_queryable(name))
            alive = (alive_token(name),)
        out[name] = {"put": put, "serve": tuple(sorted(set(serve))), "alive": alive}
    return out
