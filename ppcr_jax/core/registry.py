"""A name → value registry with the package's error messages (robots and scenarios use it)."""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["Registry"]

T = TypeVar("T")


class Registry(Generic[T]):
    """Values of type ``cls`` by their ``.name``; ``kind`` names them in errors."""

    def __init__(self, kind: str, cls: type):
        self.kind, self.cls = kind, cls
        self._items: dict[str, T] = {}
        self._factories: dict[str, object] = {}

    def register(self, item: T, replace: bool = False) -> T:
        """Add ``item`` (``replace=True`` to overwrite its name). Returns it."""
        if not isinstance(item, self.cls):
            raise ValueError(
                f"register needs a {self.cls.__module__.split('.')[1]}.{self.cls.__name__}, "
                f"got {type(item).__name__}"
            )
        if item.name in self._items and not replace:
            raise ValueError(f"{self.kind} {item.name!r} is already registered (pass replace=True)")
        self._items[item.name] = item
        return item

    def register_factory(self, name: str, factory) -> None:
        """Register ``name`` to be built by ``factory()`` on its first ``get`` (for entries
        that need an optional package or work to build); a ``ValueError`` the factory raises
        (e.g. naming the extra to install) reaches the caller."""
        self._factories[name] = factory

    def unregister(self, name: str) -> None:
        """Remove ``name`` (no error if absent)."""
        self._items.pop(name, None)
        self._factories.pop(name, None)

    def names(self) -> tuple[str, ...]:
        """The registered names (built and not yet built), in registration order."""
        return tuple(self._items) + tuple(n for n in self._factories if n not in self._items)

    def get(self, item: str | T) -> T:
        """The value called ``item`` (a value of ``cls`` is returned as is); ``ValueError``
        lists the registered names."""
        if isinstance(item, self.cls):
            return item
        if item not in self._items and item in self._factories:
            self.register(self._factories[item](), replace=True)
        if item not in self._items:
            raise ValueError(f"{self.kind} must be one of {', '.join(self.names())}, got {item!r}")
        return self._items[item]
