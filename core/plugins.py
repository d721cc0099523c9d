"""One plugin registry for readers and exporters: built-ins by import path, plugins by entry point.

Modelled on xarray's ``backends/plugins.py``. The rules are the same for
every kind of plugin:

- Built-ins are one table of ``"module:Class"`` paths, imported when their
  entry is first loaded, so a format with a heavy dependency costs nothing
  until used.
- Plugins are the entry points of the registry's group, taken in order of
  name then value; the same value found twice (a package twice on
  ``sys.path``) counts once.
- A plugin's object (a class, instantiated once, or an instance) must pass
  the registry's check, and its ``name`` must be its entry point's name.
- A plugin that fails to load or to pass the check, whose name is a
  built-in's, or whose name an earlier plugin took, is skipped: logged and
  warned about (:class:`PluginWarning`). A built-in always wins, so
  installing a package never changes what a built-in name means.
- Discovery is cached; :meth:`Registry.refresh` forgets it (tests, or after
  installing a plugin in a running process).

Origins read ``"builtin"``, ``"plugin (<distribution> <version>)"``, or
``"plugin (<module:attribute>)"`` when the distribution is unknown.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
import threading
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

logger = logging.getLogger(__name__)

T = TypeVar("T")

BUILTIN_ORIGIN = "builtin"


class PluginWarning(RuntimeWarning):
    """A third-party plugin (reader or exporter) was skipped: it failed, or clashes."""


def import_path(path: str) -> Any:
    """The object named by ``"package.module:attribute"``."""
    module_name, _, attribute = path.partition(":")
    return getattr(importlib.import_module(module_name), attribute)


def origin_of(entry_point: importlib.metadata.EntryPoint) -> str:
    """Where a plugin comes from: its distribution and version, else its import path."""
    dist = getattr(entry_point, "dist", None)
    name = getattr(dist, "name", None) if dist is not None else None
    if name:
        version = getattr(dist, "version", None)
        return f"plugin ({name} {version})" if version else f"plugin ({name})"
    return f"plugin ({entry_point.value})"


@dataclass(frozen=True, slots=True)
class Entry(Generic[T]):
    """A registered name: a built-in's import path, or a loaded plugin."""

    name: str
    origin: str
    path: str | None = None
    plugin: T | None = None


class Registry(Generic[T]):
    """Built-ins and plugins of one kind (``"reader"``, ``"exporter"``).

    Parameters
    ----------
    kind : str
        What the plugins are, for messages.
    group : str
        The entry-point group plugins register under.
    builtins : dict
        Name -> ``"module:Class"``, in the order names are listed.
    check : callable
        ``check(obj)`` raises TypeError (its message says why) unless ``obj``,
        a class or an instance, is a plugin of this kind; returns nothing.
    entry_points : callable, optional
        The installed entry points of ``group`` (default: importlib.metadata's,
        looked up at each discovery, so tests can replace them).
    """

    def __init__(self, kind: str, group: str, builtins: dict[str, str],
                 check: Callable[[Any], None],
                 entry_points: Callable[[], Iterable[importlib.metadata.EntryPoint]] | None
                 = None) -> None:
        self.kind = kind
        self.group = group
        self.builtins = dict(builtins)
        self.check = check
        self._entry_points = entry_points
        self._found: dict[str, Entry[T]] | None = None
        self._loaded: dict[str, T] = {}
        self._lock = threading.RLock()

    # --- discovery -------------------------------------------------------------------

    def entry_points(self) -> list[importlib.metadata.EntryPoint]:
        if self._entry_points is not None:
            return list(self._entry_points())
        return list(importlib.metadata.entry_points(group=self.group))

    def refresh(self) -> None:
        """Forget what was discovered and loaded; the next use discovers again."""
        with self._lock:
            self._found = None
            self._loaded.clear()

    def entries(self) -> dict[str, Entry[T]]:
        """Every registered name, built-ins first (in table order), then plugins."""
        with self._lock:
            if self._found is None:
                self._found = self._discover()
            return self._found

    def _skip(self, message: str) -> None:
        logger.warning(message)
        warnings.warn(message, PluginWarning, stacklevel=4)

    def _discover(self) -> dict[str, Entry[T]]:
        found: dict[str, Entry[T]] = {
            name: Entry(name, BUILTIN_ORIGIN, path=path) for name, path in self.builtins.items()
        }
        seen: set[tuple[str, str]] = set()
        for entry_point in sorted(self.entry_points(), key=lambda ep: (ep.name, ep.value)):
            if (entry_point.name, entry_point.value) in seen:
                continue  # the same plugin found twice on sys.path
            seen.add((entry_point.name, entry_point.value))
            name, origin = entry_point.name, origin_of(entry_point)
            if name in self.builtins:
                self._skip(f"{self.kind} plugin {name!r} from {origin} clashes with the "
                           f"built-in {self.kind} of that name; keeping the built-in")
                continue
            if name in found:
                self._skip(f"{self.kind} plugin {name!r} from {origin} clashes with the one "
                           f"from {found[name].origin}; keeping the first")
                continue
            try:
                plugin = self._instance(name, entry_point.load())
            except Exception as exc:  # a broken plugin must not break the registry
                logger.debug("%s plugin %r failed to load", self.kind, entry_point.value,
                             exc_info=True)
                where = (f" from {origin}" if origin != f"plugin ({entry_point.value})"
                         else "")
                self._skip(f"{self.kind} plugin {name!r} ({entry_point.value}){where} is "
                           f"skipped: {type(exc).__name__}: {exc}")
                continue
            found[name] = Entry(name, origin, plugin=plugin)
        return found

    def _instance(self, name: str, obj: Any) -> T:
        """``obj`` checked (a class is instantiated once, here) and named ``name``."""
        self.check(obj)
        if getattr(obj, "name", None) != name:
            raise TypeError(f"its name is {getattr(obj, 'name', None)!r}, not the entry "
                            f"point's name {name!r}")
        instance: T = obj() if isinstance(obj, type) else obj
        return instance

    # --- look-up ---------------------------------------------------------------------

    def names(self) -> tuple[str, ...]:
        return tuple(self.entries())

    def get(self, name: str) -> Entry[T] | None:
        return self.entries().get(name)

    def load(self, name: str) -> T:
        """The plugin registered as ``name``, ready to use (a built-in imported now).

        Raises KeyError for an unknown name, and ImportError when a built-in's
        module (or an optional dependency of it) cannot be imported.
        """
        with self._lock:
            if name in self._loaded:
                return self._loaded[name]
            entry = self.entries()[name]
            if entry.plugin is not None:
                loaded = entry.plugin
            else:
                assert entry.path is not None
                obj = import_path(entry.path)
                self.check(obj)
                if getattr(obj, "name", None) != name:  # this package's bug, not a user's
                    raise RuntimeError(f"{entry.path} is registered as {name!r} but names "
                                       f"itself {getattr(obj, 'name', None)!r}")
                loaded = obj() if isinstance(obj, type) else obj
            self._loaded[name] = loaded
            return loaded
