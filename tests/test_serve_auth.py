"""`swarmshape serve` beyond one laptop: API keys, the bind refusal, worker processes with a time budget and a
bounded queue, and the operations log — through requests built as the plugin's client builds them
(``sbstudio/api/base.py``: gzip JSON POSTs, the key in ``X-Skybrush-API-Key``)."""

import gzip
import io
import json
import socket
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.serve import ApiKeys, KeyFileError, WorkerPool, create_app, read_key_file


def start(app):
    import uvicorn

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    instance = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=instance.run, daemon=True)
    thread.start()
    deadline = time.time() + 30
    while not instance.started and time.time() < deadline:
        time.sleep(0.05)
    return instance, thread, f"http://127.0.0.1:{port}/api/v1/"


def call(root, path, data=None, key=None):
    """The plugin's ``_send_request``: JSON gzip-compressed, the API key header when one is set."""
    headers, body = {}, None
    if data is not None:
        body = gzip.compress(json.dumps(data).encode())
        headers = {"Content-Type": "application/json", "Content-Encoding": "gzip"}
    if key is not None:
        headers["X-Skybrush-API-Key"] = key
    request = urllib.request.Request(root + path, data=body, headers=headers, method="POST" if body else "GET")
    try:
        with urllib.request.urlopen(request, timeout=120) as response:
            return response.status, response.headers, json.load(response)
    except urllib.error.HTTPError as error:
        return error.status, error.headers, json.loads(error.read().decode())


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    path = tmp_path_factory.mktemp("keys") / "keys.txt"
    path.write_text("# studio keys\nalpha-1.key_A\n\n  beta-2   # the second designer\n")
    log = io.StringIO()
    instance, thread, root = start(create_app(keys=ApiKeys(path), log=log))
    yield root, log, path
    instance.should_exit = True
    thread.join(10)


def test_key_file_rules(tmp_path):
    (tmp_path / "k").write_text("one # c\n#only a comment\ntwo.2\n")
    assert read_key_file(tmp_path / "k") == (b"one", b"two.2")
    for text, message in (("", "holds no key"), ("# nothing\n", "holds no key"), ("good\nbad key!\n", "line 2")):
        (tmp_path / "k").write_text(text)
        with pytest.raises(KeyFileError, match=message):
            read_key_file(tmp_path / "k")
    with pytest.raises(KeyFileError, match="no such file"):
        read_key_file(tmp_path / "missing")


MATCH = {"version": 1, "source": [[0, 0, 0], [5, 0, 0]], "target": [[0, 5, 0], [5, 5, 0]]}


def test_missing_wrong_and_right_keys(keyed):
    root, log, _ = keyed
    before = len(log.getvalue().splitlines())  # the server is the module's: read only this test's lines
    status, _, answer = call(root, "queries/version")
    assert status == 403 and answer["detail"].startswith("API key missing") and "\n" not in answer["detail"]
    status, _, answer = call(root, "operations/match-points", MATCH, key="alpha-1.key_B")
    assert status == 403 and answer["detail"].startswith("API key not accepted")
    assert call(root, "queries/version", key="alpha-1.key_A")[0] == 200
    status, _, answer = call(root, "operations/match-points", MATCH, key="beta-2")
    assert status == 200 and answer["mapping"] == [0, 1]
    lines = log.getvalue().splitlines()[before:]
    assert len(lines) == 4 and "operations/match-points points=2 status=200" in lines[-1]
    assert " status=403 " in lines[0] and not any("alpha" in line or "beta" in line for line in lines)


def test_sighup_reload_keeps_the_old_keys_when_the_file_goes_bad(keyed):
    root, _, path = keyed
    keys = ApiKeys(path)
    path.write_text("gamma\n")
    assert "1 API keys loaded" in keys.reload() and keys.accepts("gamma") and not keys.accepts("beta-2")
    path.write_text("bad key\n")
    assert "not reloaded" in keys.reload() and keys.accepts("gamma")
    path.write_text("# studio keys\nalpha-1.key_A\n\n  beta-2   # the second designer\n")


@pytest.mark.parametrize("argv,message", [
    (["serve", "--host", "0.0.0.0"], "serving beyond loopback needs API keys: --api-key-file PATH"),
    (["serve", "--host", "192.168.1.20", "--port", "8123"], "--no-auth"),
])
def test_binding_beyond_loopback_without_keys_is_refused(argv, message, capsys, monkeypatch):
    import swarmshape.serve as serve

    monkeypatch.setattr(serve, "run_server", lambda *a, **k: pytest.fail("nothing may be served"))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("text,message", [(None, "no such file"), ("", "holds no key"), ("ok\nnot ok\n", "line 2")])
def test_a_bad_key_file_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, text, message):
    import swarmshape.serve as serve

    monkeypatch.setattr(serve, "run_server", lambda *a, **k: pytest.fail("nothing may be served"))
    if text is not None:
        (tmp_path / "keys").write_text(text)
    assert main(["serve", "--host", "0.0.0.0", "--api-key-file", str(tmp_path / "keys")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.fixture(scope="module")
def pooled():
    pool = WorkerPool(1, 1, max_seconds=2.0, memory_mb=4096).start()
    log = io.StringIO()
    instance, thread, root = start(create_app(pool=pool, log=log, log_json=True))
    yield root, pool, log
    instance.should_exit = True
    thread.join(10)
    pool.close()


def heavy():
    """A request far over the 2 s budget on any machine: the paper's Experiment 1 geometry at
    25,000 drones (a cold match of ~25 s on two threads; a random 16,000-point one had become
    ~2 s, too close to the budget)."""
    from swarmshape.model.formations import v_formation

    rng = np.random.default_rng(0)
    n = 25000
    return {"version": 1, "source": rng.normal(0.0, 200.0 * np.sqrt(n / 120), (n, 3)).tolist(),
            "target": v_formation(n).offsets.tolist()}


def test_over_budget_is_ended_and_the_next_request_is_served(pooled):
    root, pool, log = pooled
    restarts = pool.restarts
    status, _, answer = call(root, "operations/match-points", heavy())  # a cold match of ~25 s
    assert status == 500 and "stopped after 2 s" in answer["detail"]
    assert pool.restarts == restarts + 1  # the worker was ended, not waited for (no wall time asserted: noisy)
    status, _, answer = call(root, "operations/match-points", MATCH)
    assert status == 200 and answer["mapping"] == [0, 1]
    record = json.loads(log.getvalue().splitlines()[-1])
    assert record["operation"] == "operations/match-points" and record["status"] == 200 and record["points"] == 2


def _until(condition, what: str, seconds: float = 30.0):
    deadline = time.time() + seconds
    while not condition() and time.time() < deadline:
        time.sleep(0.01)
    assert condition(), what


def test_a_full_queue_answers_busy_at_once(pooled):
    root, pool, _ = pooled
    answers = {}
    body = heavy()  # built first: a client thread building it could send it after the small one
    slow = threading.Thread(target=lambda: answers.setdefault("slow", call(root, "operations/match-points", body)))
    slow.start()
    _until(lambda: pool.running == 1, "the heavy request never ran")
    waiting = threading.Thread(target=lambda: answers.setdefault("waiting", call(root, "operations/match-points",
                                                                                 MATCH)))
    waiting.start()
    _until(lambda: pool.full, "the small request never waited")  # the queue (1) is full
    status, headers, answer = call(root, "operations/match-points", MATCH)
    assert "slow" not in answers and "waiting" not in answers  # at once: while both still ran and waited
    assert status == 500 and answer["detail"].startswith("swarmshape serve is busy") and headers["Retry-After"] == "5"
    # issue 33: admission comes before the body is read: a planning upload stalled after its first byte
    # is answered busy at once (its 60 MiB were read whole first, and held, before)
    from urllib.parse import urlparse

    address = urlparse(root)
    with socket.create_connection((address.hostname, address.port), timeout=20) as client:
        client.sendall(f"POST {address.path}operations/match-points HTTP/1.1\r\nHost: x\r\n"
                       f"Content-Type: application/json\r\nContent-Length: {60 << 20}\r\n\r\n{{".encode())
        reply, deadline = b"", time.time() + 20
        while b"try again" not in reply and time.time() < deadline:  # headers and body may come apart
            chunk = client.recv(4096)
            if not chunk:
                break
            reply += chunk
    assert reply.startswith(b"HTTP/1.1 500") and b"swarmshape serve is busy" in reply
    assert call(root, "queries/version")[0] == 200  # queries never wait
    slow.join(60)
    waiting.join(60)
    assert answers["slow"][0] == 500 and answers["waiting"][0] == 200 and answers["waiting"][2]["mapping"] == [0, 1]


@pytest.mark.parametrize("threads, workers, expected", [(3, 1, "3"), (None, 2, None)])
def test_each_worker_runs_its_kernels_on_the_threads_asked_for(threads, workers, expected):
    import os

    pool = WorkerPool(workers, 0, max_seconds=30.0, threads=threads).start()
    try:
        pids = pool.worker_pids()
        assert len(pids) == workers
        for pid in pids:
            environ = dict(item.split("=", 1) for item in
                           open(f"/proc/{pid}/environ", "rb").read().decode().split("\0") if "=" in item)
            given = int(environ["NUMBA_NUM_THREADS"])
            if expected is not None:
                assert given == int(expected)
            else:  # by default the workers share the cores out, at least one thread each, none left over
                assert given >= 1 and given * workers <= max(os.cpu_count() or 1, workers)
                assert (given + 1) * workers > (os.cpu_count() or 1)
    finally:
        pool.close()


@pytest.mark.parametrize("value", ["0", "-2", "5000"])
def test_a_bad_thread_count_is_one_line_and_exit_2(capsys, monkeypatch, value):
    import swarmshape.serve as serve

    monkeypatch.setattr(serve, "run_server", lambda *a, **k: pytest.fail("nothing may be served"))
    assert main(["serve", "--threads-per-worker", value]) == 2
    err = capsys.readouterr().err.strip()
    assert "--threads-per-worker" in err and len(err.splitlines()) == 1
