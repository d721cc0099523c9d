"""The import rule of STYLE.md section 1, checked in fresh interpreters.

core imports nothing from the web stack, the service or the exporters;
exporters import nothing from the service. A subprocess keeps the imports of
other tests from leaking in.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

WEB = {"fastapi", "starlette", "uvicorn", "pydantic_settings"}

#: Imports a package and every module under it, then prints the top-level names loaded.
PROBE = """
import importlib, pkgutil, sys
package = importlib.import_module({package!r})
if {walk!r}:
    for module in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        importlib.import_module(module.name)
print(" ".join(sorted({{name.split(".")[0] for name in sys.modules}})))
"""


def _loaded(package: str, walk: bool) -> set[str]:
    probe = PROBE.format(package=package, walk=walk)
    return set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())


def test_core_imports_no_web_or_export_code() -> None:
    probe = "import core, sys; print(' '.join({m.split('.')[0] for m in sys.modules}))"
    loaded = set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())
    assert not loaded & {"fastapi", "starlette", "uvicorn", "service", "exporters"}


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("core", WEB | {"service", "exporters"}),
        ("exporters", WEB | {"service"}),
    ],
)
def test_every_module_keeps_the_rule(package: str, forbidden: set[str]) -> None:
    loaded = _loaded(package, walk=True)
    assert package in loaded
    assert not loaded & forbidden, f"{package} pulled in {sorted(loaded & forbidden)}"


def test_core_names_load_on_first_use() -> None:
    """``import core`` costs no numpy; every name it exports still resolves (PEP 562)."""
    probe = (
        "import sys, core; print('numpy' in sys.modules); "
        "print(all(getattr(core, name) is not None for name in core.__all__)); "
        "print(sorted(core.__all__) == sorted(core._LAZY) == sorted(set(dir(core)) & "
        "set(core._LAZY)))"
    )
    out = subprocess.check_output([sys.executable, "-c", probe], text=True).split()
    assert out == ["False", "True", "True"]
