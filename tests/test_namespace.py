"""One import name: the library and the command work beside a user's own ``core``.

A user's project very often has packages called ``core``, ``service`` or
``exporters``. Run from a directory that holds such packages (first on
``sys.path``), the installed library and CLI must still find their own
modules, and the user's must still be theirs.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np

from tests.service.conftest import xyz_bytes

MANHATTAN_MESH = Path(sys.executable).with_name("manhattan-mesh")


def _user_project(root: Path) -> Path:
    """A directory with the user's own ``core``, ``service`` and ``exporters`` packages."""
    for name in ("core", "service", "exporters"):
        package = root / name
        package.mkdir(parents=True)
        (package / "__init__.py").write_text(f"OWNER = 'the user ({name})'\n")
    return root


def test_the_library_imports_beside_packages_named_like_its_own(tmp_path: Path) -> None:
    project = _user_project(tmp_path / "project")
    probe = (
        "import core, service, exporters\n"
        "import manhattan_mesh.exporters.registry as registry\n"
        "import manhattan_mesh.service.app\n"
        "from manhattan_mesh.core.readers import read_input\n"
        "print(core.OWNER, service.OWNER, exporters.OWNER, sep='|')\n"
        "print(len(registry.available_names()) > 5, read_input.__module__)\n"
    )
    run = subprocess.run([sys.executable, "-c", probe], cwd=project, capture_output=True,
                         text=True, check=False)
    assert run.returncode == 0, run.stderr
    owners, found = run.stdout.splitlines()
    assert owners == "the user (core)|the user (service)|the user (exporters)"
    assert found == "True manhattan_mesh.core.readers"


def test_the_command_runs_beside_packages_named_like_its_own(tmp_path: Path) -> None:
    project = _user_project(tmp_path / "project")
    rng = np.random.default_rng(0)
    (project / "room.xyz").write_bytes(xyz_bytes(rng.uniform((0, 0, 0), (4, 3, 2.5),
                                                             size=(3000, 3))))
    env = {"PYTHONPATH": str(project), "PATH": "/usr/bin:/bin"}
    for argv in (["--version"], ["formats"], ["cameras"]):
        run = subprocess.run([str(MANHATTAN_MESH), *argv], cwd=project, env=env,
                             capture_output=True, text=True, check=False)
        assert run.returncode == 0, (argv, run.stderr)
    run = subprocess.run([str(MANHATTAN_MESH), "reconstruct", "room.xyz", "--out", "out"],
                         cwd=project, env=env, capture_output=True, text=True, check=False)
    # The command reached the pipeline (a random box has no room: a clear failure,
    # not an import error).
    assert "ModuleNotFoundError" not in run.stderr and "ImportError" not in run.stderr, run.stderr
    assert "No module named" not in run.stderr


def test_the_wheel_holds_one_top_level_package(tmp_path: Path) -> None:
    """Built from the source tree (links followed): ``manhattan_mesh`` and its data only."""
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-q", "-w", str(tmp_path), str(root)], check=True, capture_output=True,
                   cwd=tmp_path)
    (wheel,) = tmp_path.glob("manhattan_mesh-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    tops = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(
        (".dist-info", ".data"))}
    assert tops == {"manhattan_mesh"}, tops
    for needed in ("manhattan_mesh/cli.py", "manhattan_mesh/core/pipeline/reconstruct.py",
                   "manhattan_mesh/core/schema/scene-v1.schema.json",
                   "manhattan_mesh/core/py.typed", "manhattan_mesh/exporters/gltf.py",
                   "manhattan_mesh/service/app.py"):
        assert needed in names, needed
