"""A tracking server that accepts connections and never answers: a stage is told so in one line
naming tracking.uri, within seconds and a bounded number of retries, not after MLflow's own
limits (120 s per request, 7 retries with back-off: some 20 minutes)."""

from __future__ import annotations

import os
import socket
import subprocess
import threading
import time
from collections.abc import Iterator

import pytest
from conftest import AEROFDC
from test_detect import flight_table

from aerofdc import tracking
from aerofdc.errors import ConfigError
from aerofdc.logs.flightlog import write_log

pytestmark = pytest.mark.slow  # some 18 s of waiting on the mute server each


@pytest.fixture
def mute_server() -> Iterator[tuple[str, list[socket.socket]]]:
    """http://127.0.0.1:<port> of a socket that accepts every connection and never replies; the
    connections it accepted."""
    server = socket.create_server(("127.0.0.1", 0))
    accepted: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:  # closed by the fixture
                return

    threading.Thread(target=accept, daemon=True).start()
    yield f"http://127.0.0.1:{server.getsockname()[1]}", accepted
    server.close()
    for s in accepted:
        s.close()


def test_a_server_that_never_answers_is_named_in_one_line_after_bounded_retries(
    mute_server, monkeypatch
):
    uri, accepted = mute_server
    for key in tracking.FIRST_CONTACT:
        monkeypatch.delenv(key, raising=False)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    start = time.monotonic()
    with pytest.raises(ConfigError) as refused:
        tracking.setup(uri, "aerofdc-test")
    waited = time.monotonic() - start
    message = str(refused.value)
    assert message.startswith(f"tracking.uri {uri}: cannot reach the store") and "\n" not in message
    # one request and FIRST_CONTACT's 2 retries, each given up after 5 s, not MLflow's 120 s
    assert len(accepted) == 3
    assert waited < 60
    # the short limits held for the first contact only: later requests get MLflow's own
    assert not any(key in os.environ for key in tracking.FIRST_CONTACT)


def test_detect_on_a_registry_uri_of_a_mute_server_is_refused_in_one_line(mute_server, tmp_path):
    uri, _ = mute_server
    log = write_log(flight_table(), tmp_path / "flight.csv")
    env = {k: v for k, v in os.environ.items() if k not in tracking.FIRST_CONTACT}
    done = subprocess.run(
        [str(AEROFDC), "detect", str(log), "--model", "models:/aerofdc-vgg16-fdc@best"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**env, "MLFLOW_TRACKING_URI": uri},
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and f"tracking.uri {uri}" in done.stderr, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.csv"]  # no prediction file
