"""The import rule of STYLE.md section 1, checked in fresh interpreters.

core imports nothing from the web stack, the service or the exporters;
exporters import nothing from the service. A subprocess keeps the imports of
other tests from leaking in. A loaded module is named by its layer: the
part after ``manhattan_mesh.`` (``core``, ``exporters``, ``service``, ``cli``),
else its top-level name (``numpy``, ``fastapi``).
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
print(" ".join(sorted({{LAYER}})))
""".replace("{{LAYER}}", "{{(n.split('.') + [''])[1] if n.startswith('manhattan_mesh.') else "
            "n.split('.')[0] for n in sys.modules}}")


def _loaded(package: str, walk: bool) -> set[str]:
    probe = PROBE.format(package=package, walk=walk)
    return set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())


def test_core_imports_no_web_or_export_code() -> None:
    loaded = _loaded("manhattan_mesh.core", walk=False)
    assert "core" in loaded
    assert not loaded & {"fastapi", "starlette", "uvicorn", "service", "exporters"}


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("manhattan_mesh.core", WEB | {"service", "exporters", "cli"}),
        ("manhattan_mesh.exporters", WEB | {"service", "cli"}),
    ],
)
def test_every_module_keeps_the_rule(package: str, forbidden: set[str]) -> None:
    loaded = _loaded(package, walk=True)
    assert package.rsplit(".", 1)[-1] in loaded
    assert not loaded & forbidden, f"{package} pulled in {sorted(loaded & forbidden)}"


def test_core_names_load_on_first_use() -> None:
    """``import manhattan_mesh.core`` costs no numpy; every name it exports resolves (PEP 562)."""
    probe = (
        "import sys; import manhattan_mesh.core as core; print('numpy' in sys.modules); "
        "print(all(getattr(core, name) is not None for name in core.__all__)); "
        "print(sorted(core.__all__) == sorted(core._LAZY) == sorted(set(dir(core)) & "
        "set(core._LAZY)))"
    )
    out = subprocess.check_output([sys.executable, "-c", probe], text=True).split()
    assert out == ["False", "True", "True"]
