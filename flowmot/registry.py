"""Registries: one per extension point (flow estimators, trackers, detector presets, ...).

An entry is a factory plus the capabilities the rest of the code asks about ("does this
tracker use scene flow?", "does this estimator need labels?"), so no module tests a name
like ``tracker == "flowmot"`` or probes an object for a method (:meth:`Registry.entry_of`
finds the entry of an object the registry built). CLI choices, docs tables and tests are
read from the registry, and adding an estimator or a tracker is one new file plus one
``register`` call::

    from flowmot.flow.estimators import ESTIMATORS

    @ESTIMATORS.register("mine", summary="my estimator", needs_labels=False)
    def make_mine(**options):
        return MyEstimator(**options)

See ``docs/architecture.md`` ("How to add ...") for each extension point.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from flowmot.errors import InputError

T = TypeVar("T")


@dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered name: its factory, a one-line summary and its capabilities."""

    name: str
    factory: Callable[..., T]
    summary: str = ""
    capabilities: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, key: str) -> Any:
        # Capabilities read as attributes: ``TRACKERS.entry("flowmot").uses_flow``.
        capabilities = object.__getattribute__(self, "capabilities")
        if key in capabilities:
            return capabilities[key]
        raise AttributeError(f"{self.name!r} has no capability {key!r}")


class Registry(Generic[T]):
    """Names -> :class:`Entry`, in registration order.

    Args:
        kind: what the entries are, for error messages ("flow estimator").
        defaults: capabilities every entry has unless its registration says otherwise.
    """

    def __init__(self, kind: str, **defaults: Any):
        self.kind = kind
        self.defaults = defaults
        self._entries: dict[str, Entry[T]] = {}
        self._built: dict[int, str] = {}  # id of a live object create() built -> its name

    def register(self, name: str, factory: Callable[..., T] | None = None, *,
                 summary: str = "", replace: bool = False, **capabilities: Any):
        """Register ``factory`` under ``name``; usable as a decorator when ``factory`` is None.

        Registering a taken name raises ``ValueError`` unless ``replace=True`` (tests use
        it to register toys idempotently).
        """
        unknown = set(capabilities) - set(self.defaults)
        if unknown and self.defaults:
            raise ValueError(f"{self.kind} {name!r}: unknown capabilities {sorted(unknown)} "
                             f"(known: {sorted(self.defaults)})")

        def add(f: Callable[..., T]) -> Callable[..., T]:
            if name in self._entries and not replace:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self._entries[name] = Entry(name, f, summary, {**self.defaults, **capabilities})
            return f

        return add if factory is None else add(factory)

    def unregister(self, name: str) -> None:
        """Remove ``name`` (for tests that register a toy entry)."""
        self._entries.pop(name, None)

    def entry(self, name: str) -> Entry[T]:
        """The entry of ``name``; an unknown name is an InputError listing the valid ones."""
        try:
            return self._entries[name]
        except KeyError:
            raise InputError(f"unknown {self.kind} {name!r} (choose from "
                             f"{', '.join(self._entries)})") from None

    def create(self, name: str, **options: Any) -> T:
        """Build the object registered as ``name`` (:meth:`entry_of` then answers its entry)."""
        built = self.entry(name).factory(**options)
        try:
            weakref.finalize(built, self._built.pop, id(built), None)
        except TypeError:  # not weak-referenceable: it cannot be told apart once freed
            return built
        self._built[id(built)] = name
        return built

    def entry_of(self, built: object) -> Entry[T] | None:
        """The entry whose factory built ``built`` (through :meth:`create`), or ``None`` for
        an object built some other way: callers ask its capabilities here, not the object."""
        name = self._built.get(id(built))
        return None if name is None else self._entries.get(name)

    def names(self, **where: Any) -> tuple[str, ...]:
        """Registered names, optionally only those whose capabilities match ``where``."""
        return tuple(n for n, e in self._entries.items()
                     if all(e.capabilities.get(k) == v for k, v in where.items()))

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[Entry[T]]:
        return iter(list(self._entries.values()))

    def __len__(self) -> int:
        return len(self._entries)
