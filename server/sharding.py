"""Several planning services on one prefix: who owns which team (``docs/protocol.md``).

Every instance declares the liveliness token ``<prefix>/@planner/<instance-id>`` (its Zenoh
session id) and follows the others' tokens. A team is owned by the live instance with the
highest rendezvous weight ``blake2b(instance-id, team)`` (highest random weight hashing:
when an instance leaves, only its teams move, spread over the others; when one joins, it
takes about 1/n of the teams, from every instance). Every instance and every client computes
the same owner from the same set of tokens (:func:`owner_of`).

The ``@planner`` chunk is verbatim in Zenoh (a chunk starting with ``@``): the services'
wildcards ``<prefix>/*/plan`` etc. never match these keys, and no team can be named so.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Iterable

INSTANCE_CHUNK = "@planner"


def instance_key(prefix: str, instance: str) -> str:
    """``<prefix>/@planner/<instance>``: an instance's liveliness token."""
    return f"{prefix}/{INSTANCE_CHUNK}/{instance}"


def every_instance_key(prefix: str) -> str:
    return f"{prefix}/{INSTANCE_CHUNK}/*"


def instance_of(prefix: str, key: str) -> str | None:
    """The instance id of a token key, ``None`` if ``key`` is not one."""
    head = f"{prefix}/{INSTANCE_CHUNK}/"
    rest = key[len(head) :] if key.startswith(head) else ""
    return rest if rest and "/" not in rest else None


def weight(instance: str, team: str) -> int:
    """The rendezvous weight of ``team`` on ``instance`` (64 bits of BLAKE2b)."""
    digest = hashlib.blake2b(f"{instance}\x00{team}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def owner_of(team: str, instances: Iterable[str]) -> str | None:
    """The instance owning ``team`` among ``instances`` (``None`` if there are none)."""
    return max(instances, key=lambda instance: (weight(instance, team), instance), default=None)


def live_instances(session, prefix: str, timeout: float = 1.0) -> list[str]:
    """The instance ids whose tokens exist now, as a client sees them (a liveliness get)."""
    found = []
    for reply in session.liveliness().get(every_instance_key(prefix), timeout=timeout):
        if reply.ok is not None:
            instance = instance_of(prefix, str(reply.ok.key_expr))
            if instance is not None:
                found.append(instance)
    return sorted(set(found))


class Membership:
    """The live instances as this one sees them; safe from any thread.

    ``version`` grows at every change, so the worker can tell cheaply that ownership moved.
    """

    def __init__(self, prefix: str, me: str) -> None:
        self.prefix = prefix
        self.me = me
        self._others: set[str] = set()
        self._lock = threading.Lock()
        self.version = 0

    def instances(self) -> list[str]:
        with self._lock:
            return sorted({self.me, *self._others})

    def owns(self, team: str) -> bool:
        with self._lock:
            return owner_of(team, {self.me, *self._others}) == self.me

    def owner(self, team: str) -> str:
        with self._lock:
            return owner_of(team, {self.me, *self._others})

    def update(self, key: str, alive: bool) -> bool:
        """A token appeared (``alive``) or went; whether the set changed."""
        instance = instance_of(self.prefix, key)
        if instance is None or instance == self.me:
            return False
        with self._lock:
            before = len(self._others)
            (self._others.add if alive else self._others.discard)(instance)
            changed = len(self._others) != before
            if changed:
                self.version += 1
            return changed
