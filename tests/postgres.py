"""A throwaway PostgreSQL server for the tests (and for trying the shared study by hand).

Debian's `postgresql` package puts initdb and pg_ctl in /usr/lib/postgresql/<major>/bin. The
server refuses to run as root, so as root the cluster belongs to the `postgres` user and its
commands run through `runuser`. It listens on a free 127.0.0.1 port with a private socket
directory, trusts local connections (no password), and is gone when stopped.

    uv run python tests/postgres.py     # start one, print its URL, stop it on Ctrl-C
"""

from __future__ import annotations

import os
import pwd
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

USER = "aerofdc"  # the cluster's superuser


def server_binaries() -> Path | None:
    """The directory holding initdb and pg_ctl (the newest Debian major, else PATH), or None."""
    debian = sorted(
        Path("/usr/lib/postgresql").glob("*/bin/initdb"), key=lambda p: int(p.parts[-3])
    )
    if debian:
        return debian[-1].parent
    found = shutil.which("initdb")
    return Path(found).parent if found and shutil.which("pg_ctl") else None


def missing() -> str | None:
    """Why no server can start here, or None."""
    if server_binaries() is None:
        return "no PostgreSQL server binaries (initdb, pg_ctl): apt-get install postgresql"
    if os.geteuid() == 0:
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root, and there is no `postgres` user to run the server as"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Postgres:
    """One cluster in a fresh directory: `start()`, `create_database(name)` -> URL, `stop()`."""

    def __init__(self) -> None:
        found = server_binaries()
        assert found is not None, missing()
        self.bin = found
        # not under pytest's tmp dirs: those are mode 0700, and the server may run as `postgres`
        self.root = Path(tempfile.mkdtemp(prefix="aerofdc-pg-"))
        self.data, self.sockets = self.root / "data", self.root / "sockets"
        self.sockets.mkdir()
        self.port = free_port()
        self.as_user: list[str] = []
        if os.geteuid() == 0:
            self.as_user = ["runuser", "-u", "postgres", "--"]
            shutil.chown(self.root, "postgres")
            shutil.chown(self.sockets, "postgres")

    def _run(self, tool: str, *args: str) -> None:
        cmd = [*self.as_user, str(self.bin / tool), *args]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            log = self.root / "server.log"
            tail = log.read_text()[-2000:] if log.exists() else ""
            raise RuntimeError(f"{tool} failed:\n{done.stdout}{done.stderr}{tail}")

    def start(self) -> Postgres:
        self._run("initdb", "-D", str(self.data), "-U", USER, "--auth=trust", "-E", "UTF8")
        options = (
            f"-p {self.port} -k {self.sockets} -c listen_addresses=127.0.0.1 "
            # a test server: durability traded for speed
            "-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        )
        self._run(
            "pg_ctl",
            "-D",
            str(self.data),
            "-l",
            str(self.root / "server.log"),
            "-o",
            options,
            "-w",
            "-t",
            "60",
            "start",
        )
        return self

    def url(self, database: str = "postgres") -> str:
        """The SQLAlchemy URL of `database` (what tune.storage and MLflow take)."""
        return f"postgresql+psycopg2://{USER}@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        import psycopg2

        conn = psycopg2.connect(host="127.0.0.1", port=self.port, user=USER, dbname="postgres")
        conn.autocommit = True  # CREATE DATABASE cannot run in a transaction
        try:
            with conn.cursor() as cur:
                cur.execute(f'CREATE DATABASE "{name}"')
        finally:
            conn.close()
        return self.url(name)

    def stop(self) -> None:
        if (self.data / "postmaster.pid").exists():
            self._run("pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)


if __name__ == "__main__":
    if reason := missing():
        sys.exit(f"postgres: {reason}")
    server = Postgres().start()
    names = sys.argv[1:] or ["optuna", "mlflow"]
    for name in names:
        print(server.create_database(name), flush=True)
    print("PostgreSQL is running; Ctrl-C stops it and deletes its data", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        server.stop()
