"""Name -> class registries, filled by decorators and by Python entry points.

A built-in module is found by convention: `modpack/modules/<name>/module.py` with
`MODULE = <class>`. Follower backends and third-party modules register through entry
points (see pyproject.toml). Nothing dispatches on names with if/else.
"""

from __future__ import annotations

import importlib
import importlib.util
from importlib.metadata import entry_points
from typing import Callable, Generic, TypeVar

T = TypeVar("T")


class UnknownName(LookupError):
    """No class is registered under a name (str() is the one line for the user)."""


class Registry(Generic[T]):
    def __init__(self, kind: str, entry_point_group: str, builtin_package: str | None = None):
        self.kind = kind
        self.entry_point_group = entry_point_group
        self.builtin_package = builtin_package
        self._classes: dict[str, type[T]] = {}
        self._entry_points: dict[str, object] | None = None

    def register(self, name: str) -> Callable[[type[T]], type[T]]:
        def decorate(cls: type[T]) -> type[T]:
            self._classes[name] = cls
            return cls

        return decorate

    def _discover(self) -> dict[str, object]:
        if self._entry_points is None:
            self._entry_points = {ep.name: ep for ep in entry_points(group=self.entry_point_group)}
        return self._entry_points

    def _builtin_names(self) -> set[str]:
        if self.builtin_package is None:
            return set()
        import pkgutil

        package = importlib.import_module(self.builtin_package)
        names = set()
        for info in pkgutil.iter_modules(package.__path__):
            if info.ispkg and importlib.util.find_spec(f"{self.builtin_package}.{info.name}.module") is not None:
                names.add(info.name)
        return names

    def _builtin(self, name: str) -> type[T] | None:
        if self.builtin_package is None or name not in self._builtin_names():
            return None
        module = importlib.import_module(f"{self.builtin_package}.{name}.module")
        return getattr(module, "MODULE")

    def names(self) -> list[str]:
        return sorted(set(self._classes) | set(self._discover()) | self._builtin_names())

    def get(self, name: str) -> type[T]:
        if name in self._classes:
            return self._classes[name]
        builtin = self._builtin(name)
        if builtin is not None:
            self._classes[name] = builtin
            return builtin
        ep = self._discover().get(name)
        if ep is None:
            have = ", ".join(self.names()) or "none yet"
            raise UnknownName(f"no {self.kind} is registered under '{name}' (registered: {have})")
        try:
            cls = ep.load()
        except (ImportError, AttributeError) as err:
            raise UnknownName(f"the {self.kind} '{name}' is registered ({ep.value}) but does not load: {err}") from None
        self._classes[name] = cls
        return cls

    def __contains__(self, name: str) -> bool:
        return name in self._classes or name in self._discover()


modules: Registry = Registry("module", "modpack.modules", builtin_package="modpack.modules")
followers: Registry = Registry("follower backend", "modpack.followers")
tasks: Registry = Registry("task", "modpack.tasks")
