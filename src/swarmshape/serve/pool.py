"""Worker processes for the heavy operations of ``swarmshape serve``: a bounded queue and a time budget.

:class:`WorkerPool` keeps ``workers`` processes (``multiprocessing`` "spawn": fresh interpreters,
nothing inherited from the server's threads), each warmed up (:func:`~swarmshape.serve.work.warm_up`)
before it takes work, and one thread per process in the server that feeds it jobs from one
``queue.Queue`` of at most ``queue`` waiting jobs. Guarantees:

* **Bounded work.** At most ``workers`` jobs run and ``queue`` wait; :meth:`submit` beyond that
  raises :class:`Busy` at once (no waiting, nothing read further).
* **Time budget.** A job running for more than ``max_seconds`` (counted from when its worker takes
  it) is answered with status 500 and a one-line ``detail``; its process is killed (SIGKILL) and a
  new one is started and warmed up before that slot takes the next job. A worker that dies (a crash,
  the memory bound) is answered and replaced the same way.
* **Memory.** Each worker's address space is limited to ``memory_mb`` (``RLIMIT_AS``; a request
  that needs more fails in that worker with a 500, the server and other workers unaffected). The
  server process holds at most ``workers + queue`` request bodies, each within its body limit.
* **Threads.** Each worker's compiled kernels use ``threads`` threads (default ``cores // workers``,
  at least 1), so by default the workers together use the cores without oversubscribing them: one
  worker alone then runs a large plan on every core, and a second worker adds throughput only where
  the kernels did not already use them.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import queue
import threading
import time

from swarmshape.serve.work import Answer, json_answer, worker_main

__all__ = ["WorkerPool", "Busy"]


class Busy(Exception):
    """Every worker is busy and the queue is full."""


class WorkerPool:
    """``workers`` processes fed from a queue of at most ``queue`` jobs (module docstring)."""

    def __init__(self, workers: int, queue_size: int, max_seconds: float, memory_mb: int | None = None,
                 threads: int | None = None):
        if workers < 1 or queue_size < 0 or not max_seconds > 0 or (threads is not None and threads < 1):
            raise ValueError("workers >= 1, queue >= 0, max_seconds > 0 and threads >= 1 are needed")
        self.workers, self.queue_size, self.max_seconds, self.memory_mb = workers, queue_size, max_seconds, memory_mb
        self.threads = threads or max(1, (os.cpu_count() or 1) // workers)
        self._jobs: queue.Queue = queue.Queue(maxsize=queue_size + workers)  # a ceiling; submit() keeps the bound
        self._open = queue_size
        self._context = multiprocessing.get_context("spawn")
        self._slots: list = [None] * workers
        self._threads: list[threading.Thread] = []
        self._running = 0
        self._lock = threading.Lock()
        self.restarts = 0

    def _spawn(self):
        parent, child = self._context.Pipe()
        env = os.environ
        threads = str(self.threads)
        saved = {k: env.get(k) for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "SWARMSHAPE_WORKER_MEMORY_MB")}
        env["NUMBA_NUM_THREADS"] = env["OMP_NUM_THREADS"] = threads
        env["SWARMSHAPE_WORKER_MEMORY_MB"] = str(self.memory_mb or "unbounded")
        try:
            process = self._context.Process(target=worker_main, args=(child, self.memory_mb), daemon=True,
                                            name="swarmshape-serve-worker")
            process.start()
        finally:
            for key, value in saved.items():
                if value is None:
                    env.pop(key, None)
                else:
                    env[key] = value
        child.close()
        if not parent.poll(300) or parent.recv() != "ready":
            process.kill()
            raise RuntimeError("a serve worker did not start")
        return process, parent

    def start(self) -> "WorkerPool":
        """Start and warm up every worker (blocks until they are ready)."""
        for k in range(self.workers):
            self._slots[k] = self._spawn()
        for k in range(self.workers):
            thread = threading.Thread(target=self._feed, args=(k,), daemon=True, name=f"swarmshape-serve-feed-{k}")
            thread.start()
            self._threads.append(thread)
        return self

    def worker_pids(self) -> list[int]:
        """The process ids of the workers now running (a replaced worker's successor included)."""
        return [slot[0].pid for slot in self._slots if slot is not None]

    def _replace(self, k: int) -> None:
        process, connection = self._slots[k]
        process.kill()
        process.join(10)
        connection.close()
        self.restarts += 1
        self._slots[k] = self._spawn()

    def _run(self, k: int, job) -> Answer:
        process, connection = self._slots[k]
        operation = job[0]
        try:
            connection.send(job)
            if connection.poll(self.max_seconds):
                return Answer(*connection.recv())
            detail = (f"operations/{operation}: stopped after {self.max_seconds:g} s, this server's time budget "
                      "per request (swarmshape serve --max-seconds); try fewer points or ask the server's operator")
        except (EOFError, OSError):
            detail = (f"operations/{operation}: the worker ended while computing it (out of its memory bound of "
                      f"{self.memory_mb or 'unbounded'} MB?); the server is still up")
        self._replace(k)
        return json_answer({"detail": detail}, 500)

    def _feed(self, k: int) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            future, loop, job = item
            with self._lock:
                self._running += 1
            try:
                answer = self._run(k, job)
            except Exception as error:  # noqa: BLE001 — the slot must keep serving
                answer = json_answer({"detail": f"internal error: {type(error).__name__}: {error}"}, 500)
            with self._lock:
                self._running -= 1
            loop.call_soon_threadsafe(_settle, future, answer)

    @property
    def waiting(self) -> int:
        return self._jobs.qsize()

    @property
    def running(self) -> int:
        """Jobs a worker is computing now."""
        with self._lock:
            return self._running

    def _full(self) -> bool:
        idle = self._running < self.workers and self._jobs.qsize() < self.workers - self._running
        return not idle and self._jobs.qsize() >= self._open

    @property
    def full(self) -> bool:
        """Whether :meth:`submit` would now raise :class:`Busy` (checked before a render body is read)."""
        with self._lock:
            return self._full()

    async def submit(self, operation: str, raw: bytes, encoding: str) -> Answer:
        """The answer of a worker to the job; :class:`Busy` at once when ``workers`` run and ``queue`` wait."""
        loop = asyncio.get_running_loop()
        future = loop.create_future()
        with self._lock:
            if self._full():
                raise Busy()
            try:
                self._jobs.put_nowait((future, loop, (operation, raw, encoding)))
            except queue.Full:
                raise Busy() from None
        return await future

    def close(self) -> None:
        for _ in self._threads:
            try:
                self._jobs.put_nowait(None)
            except queue.Full:
                break
        deadline = time.time() + 5
        for process, connection in filter(None, self._slots):
            connection.close()
            process.join(max(0.0, deadline - time.time()))
            if process.is_alive():
                process.kill()


def _settle(future, answer) -> None:
    if not future.done():
        future.set_result(answer)
