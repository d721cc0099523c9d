"""A throwaway PostgreSQL server for the tests of the service's PostgreSQL job store.

:func:`postgres_server` runs Debian's ``initdb`` and ``pg_ctl`` (package
``postgresql``; ``tools/system-deps.sh --test`` installs it) on a fresh data
directory, listening on 127.0.0.1 and a free port only, with trust
authentication for one user. As root it runs them as the ``postgres`` user
(PostgreSQL refuses to run as root). :meth:`PostgresServer.database` makes a
fresh database per app, so tests never see each other's jobs.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from itertools import count
from pathlib import Path
from typing import Any

from tests.service._live import free_port

USER = "manhattan"


def postgres_bindir() -> Path | None:
    """Where ``initdb`` and ``pg_ctl`` are (Debian keeps them out of PATH), or None."""
    for candidate in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if Path(candidate, "initdb").exists() and Path(candidate, "pg_ctl").exists():
            return Path(candidate)
    found = shutil.which("initdb")
    return Path(found).parent if found else None


@dataclass
class PostgresServer:
    bindir: Path
    root: Path
    port: int
    _names: count[int] = field(default_factory=count)

    @property
    def url(self) -> str:
        return f"postgresql://{USER}@127.0.0.1:{self.port}/postgres"

    def _run(self, *argv: str) -> None:
        command = [str(self.bindir / argv[0]), *argv[1:]]
        if os.geteuid() == 0:
            command = ["runuser", "-u", "postgres", "--", *command]
        subprocess.run(command, check=True, capture_output=True, timeout=60)

    def start(self) -> None:
        self._run("pg_ctl", "-D", str(self.root / "data"), "-l", str(self.root / "log"), "-w",
                  "-o", f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 "
                        "-c fsync=off -c max_connections=200", "start")

    def stop(self) -> None:
        self._run("pg_ctl", "-D", str(self.root / "data"), "-m", "fast", "-w", "stop")

    def restart_under(self, client: Any, while_down: Callable[[], None] | None = None) -> None:
        """Stop the server and start it again under a live service (``client``).

        While it is down the service must be unready, its database check failing
        (and ``while_down`` runs); once it is back the service must be ready again
        within 30 s, by itself.
        """
        self.stop()
        try:
            ready = client.get("/readyz")
            assert ready.status_code == 503, ready.text
            assert ready.json()["checks"]["database"] != "ok"
            if while_down is not None:
                while_down()
        finally:
            self.start()
        deadline = time.monotonic() + 30
        while client.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the service did not recover"
            time.sleep(0.2)

    def database(self) -> str:
        """A new, empty database: its URL."""
        import psycopg

        name = f"mm_{os.getpid()}_{next(self._names)}"
        with psycopg.connect(self.url, autocommit=True) as connection:
            connection.execute(f"CREATE DATABASE {name}")
        return f"postgresql://{USER}@127.0.0.1:{self.port}/{name}"


@contextlib.contextmanager
def postgres_server() -> Iterator[PostgresServer]:
    """A running server; stopped and removed afterwards. Raises FileNotFoundError without
    PostgreSQL's programs."""
    bindir = postgres_bindir()
    if bindir is None:
        raise FileNotFoundError("PostgreSQL's initdb and pg_ctl are not installed "
                                "(Debian package postgresql; tools/system-deps.sh --test)")
    root = Path(tempfile.mkdtemp(prefix="mm-postgres-"))
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
    server = PostgresServer(bindir, root, free_port())
    try:
        server._run("initdb", "-D", str(root / "data"), "-U", USER, "--auth=trust", "-E", "UTF8")
        server.start()
        yield server
    finally:
        with contextlib.suppress(Exception):
            server.stop()
        shutil.rmtree(root, ignore_errors=True)
