"""Registries: named things of one kind (mesh generators, studies), each registering itself.

An unknown name is refused with the closest valid names (:class:`~icrit.errors.UnknownNameError`),
a name registered twice is a programming error.

Examples
--------
>>> shapes = Registry("shape")
>>> shapes.add("square", 4)
4
>>> shapes.named("squere")
Traceback (most recent call last):
...
icrit.errors.UnknownNameError: unknown shape 'squere' (did you mean 'square'?); valid: square
"""

from __future__ import annotations

from typing import Generic, TypeVar

from icrit.errors import UnknownNameError

T = TypeVar("T")


class Registry(dict[str, T], Generic[T]):
    """A dict of named items of one ``kind`` (the word the error messages use)."""

    def __init__(self, kind: str):
        super().__init__()
        #: What the items are, for messages (e.g. ``"mesh.generator"``).
        self.kind = kind

    def add(self, name: str, item: T) -> T:
        """Register ``item`` under ``name`` (new) and return it."""
        if name in self:
            raise ValueError(f"{self.kind} {name!r} registered twice")
        self[name] = item
        return item

    def named(self, name: str) -> T:
        """The item called ``name``; an unknown name lists the valid ones (closest first)."""
        if name not in self:
            raise UnknownNameError(self.kind, name, self)
        return self[name]
