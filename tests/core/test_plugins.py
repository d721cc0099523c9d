"""The one plugin registry (readers and exporters): its rules, on a kind of its own."""

from __future__ import annotations

import re
import sys
import types
import warnings
from importlib.metadata import EntryPoint
from typing import Any, ClassVar

import pytest

from manhattan_mesh.core.plugins import PluginWarning, Registry

GROUP = "manhattan_mesh.test_things"


class Thing:
    name: ClassVar[str] = "thing"

    def run(self) -> str:
        return self.name


class OtherThing(Thing):
    name: ClassVar[str] = "other"


class SecondThing(Thing):
    name: ClassVar[str] = "thing2"


class NotAThing:
    name: ClassVar[str] = "broken"


def _check(obj: Any) -> None:
    if not callable(getattr(obj, "run", None)):
        raise TypeError("it has no run() method")


@pytest.fixture
def module(monkeypatch: pytest.MonkeyPatch) -> str:
    fake = types.ModuleType("fake_things")
    for cls in (Thing, OtherThing, SecondThing, NotAThing):
        setattr(fake, cls.__name__, cls)
    monkeypatch.setitem(sys.modules, fake.__name__, fake)
    return fake.__name__


def _registry(*points: tuple[str, str]) -> Registry[Thing]:
    entry_points = [EntryPoint(name, value, GROUP) for name, value in points]
    return Registry("thing", GROUP, {"thing": "fake_things:Thing"}, _check,
                    entry_points=lambda: entry_points)


def test_builtins_first_then_plugins_each_loaded_once(module: str) -> None:
    registry = _registry(("other", f"{module}:OtherThing"))
    assert registry.names() == ("thing", "other")
    assert registry.get("thing").origin == "builtin"  # type: ignore[union-attr]
    assert registry.get("other").origin == f"plugin ({module}:OtherThing)"  # type: ignore[union-attr]
    first = registry.load("other")
    assert first.run() == "other" and registry.load("other") is first
    assert registry.load("thing").run() == "thing"
    with pytest.raises(KeyError):
        registry.load("nothing")


def test_the_same_plugin_found_twice_counts_once(module: str) -> None:
    registry = _registry(("other", f"{module}:OtherThing"), ("other", f"{module}:OtherThing"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning: it is one plugin
        assert registry.names() == ("thing", "other")


@pytest.mark.parametrize(("points", "says"), [
    ((("thing", "fake_things:OtherThing"),), "keeping the built-in"),
    ((("thing2", "fake_things:SecondThing"), ("thing2", "fake_things:Thing")),
     "keeping the first"),
    ((("broken", "fake_things:NotAThing"),), "no run() method"),
    ((("other", "fake_things:SecondThing"),), "not the entry point's name"),
    ((("gone", "no_such_module_anywhere:Thing"),), "ModuleNotFoundError"),
], ids=["clashes with a built-in", "clashes with a plugin", "fails the check",
        "misnamed", "fails to load"])
def test_a_plugin_that_cannot_be_used_is_skipped_with_a_warning(
        module: str, points: tuple[tuple[str, str], ...], says: str) -> None:
    registry = _registry(*points)
    with pytest.warns(PluginWarning, match=re.escape(says)) as record:
        names = registry.names()
    assert all("thing plugin" in str(w.message) for w in record)
    assert names[0] == "thing" and registry.load("thing").run() == "thing"
    assert len(names) == 1 + (says == "keeping the first")


def test_refresh_discovers_again(module: str) -> None:
    calls: list[int] = []
    points = [EntryPoint("other", f"{module}:OtherThing", GROUP)]

    def entry_points() -> list[EntryPoint]:
        calls.append(1)
        return points

    registry: Registry[Thing] = Registry("thing", GROUP, {}, _check, entry_points=entry_points)
    registry.names()
    registry.load("other")
    assert len(calls) == 1
    registry.refresh()
    assert registry.names() == ("other",) and len(calls) == 2
