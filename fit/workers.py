"""Local workers of a batch: one process per worker, each fitting one drawing at a time.

Each worker is a fresh (spawned) Python process pinned to its share of the cores, so that two
JAX runtimes do not each start a thread per core and fight for them; all share the persistent
compile cache, so a program one worker compiled the others read: until the batch's first fit
has ended, only one worker fits (the others would compile the very same programs at once). A
worker keeps its compiled programs between drawings: only its first fit of each size pays for
reading them, and only the batch's first of each size for compiling them.

A stop (Ctrl-C, SIGTERM) reaches every worker as SIGTERM: each fit under way writes its
checkpoint and reports itself interrupted, and the pool waits for them all before it returns,
so no worker outlives the command. A worker that dies (killed, or crashed inside XLA) fails its
drawing and is replaced.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from collections import deque
from multiprocessing.connection import wait
from typing import Iterator

from diffhair.errors import DiffhairError

from .batch import BatchInterrupted, Task, failed_row, run_task, worker_environment

#: Seconds the workers get, after a stop, to write their checkpoints before they are killed.
STOP_GRACE_S = 120.0


def cores_for(index: int, workers: int) -> list[int] | None:
    """The cores worker ``index`` of ``workers`` runs on: an equal share of those this process
    may use (None: all of them, for a single worker or more workers than cores)."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if workers <= 1 or workers > len(cores):
        return None
    share = len(cores) // workers
    return cores[index * share:(index + 1) * share]


def _worker_main(conn, cores) -> None:
    """A worker: fit the tasks the pool sends, one at a time, until it sends None or a stop."""
    from diffhair import stop
    from diffhair.runtime import release_compiled_near_map_limit

    with stop.stop_on_signals():
        try:
            worker_environment(cores)
            conn.send(("ready", None))
            while not stop.requested():
                task = conn.recv()
                if task is None:
                    break
                row = run_task(task)
                with stop.deferred():  # a stop now must not lose the row being sent
                    conn.send(("row", row))
                release_compiled_near_map_limit()  # many fits compile many programs (diffhair.runtime)
        except (KeyboardInterrupt, EOFError, BrokenPipeError):
            pass
    conn.close()
    # An interrupted fit may leave an XLA compile running on JAX's threads; the interpreter's
    # teardown under them can crash (cli.main). Everything is sent: leave without it.
    os._exit(0)


class _Worker:
    def __init__(self, ctx, index: int, workers: int):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, cores_for(index, workers)), daemon=True,
                                   name=f"diffhair-fit-{index}")
        self.process.start()
        child.close()
        self.index = index
        self.task: Task | None = None
        self.ready = False
        self.eof = False

    def gone(self) -> bool:
        """Whether the worker has ended and everything it sent has been read."""
        if not self.eof and self.conn.poll():
            return False  # something (a row, or the end) is still to be read
        if self.process.is_alive():
            if not self.eof:
                return False
            self.process.join(5.0)  # its end is read: it is on its way out
        return True

    def exit_said(self) -> str:
        code = self.process.exitcode
        return f"signal {-code}" if code is not None and code < 0 else f"exit {code}"

    def signal(self, sig: int) -> None:
        try:
            os.kill(self.process.pid, sig)
        except (ProcessLookupError, TypeError):
            pass


class LocalPool:
    def __init__(self, workers: int):
        self.workers = workers

    def run(self, tasks: list[Task]) -> Iterator[dict]:
        """Rows as the fits end; BatchInterrupted (with the interrupted rows) after a stop."""
        ctx = mp.get_context("spawn")  # not fork: JAX's threads do not survive a fork
        todo = deque(tasks)
        pool = [_Worker(ctx, i, self.workers) for i in range(min(self.workers, len(tasks)))]
        try:
            yield from self._serve(ctx, pool, todo)
        except KeyboardInterrupt:
            raise BatchInterrupted(self._stop(pool)) from None
        finally:
            self._end(pool)

    def _serve(self, ctx, pool: list[_Worker], todo: deque) -> Iterator[dict]:
        warm = False  # until a fit has ended, one worker at a time (the others would compile the same)
        while todo or any(w.task for w in pool):
            for w in pool:
                if w.ready and w.task is None and todo and (warm or not any(x.task for x in pool)):
                    w.task = todo.popleft()
                    w.conn.send(w.task)
            ready = wait([w.conn for w in pool] + [w.process.sentinel for w in pool])
            for w in list(pool):
                if w.conn not in ready and w.process.sentinel not in ready:
                    continue
                task = w.task
                row = self._hear(w)
                if row is not None:
                    warm = warm or row["status"] == "done"
                    yield row
                if not w.gone():
                    continue
                pool.remove(w)  # dead: its drawing fails, and another worker takes its place
                if not w.ready:  # it never started (from Python: fit_many called without a main guard?)
                    raise DiffhairError(f"a worker process could not start ({w.exit_said()}); from a Python "
                                        f"script, call fit_many under `if __name__ == \"__main__\":` "
                                        f"(docs/batch.md)")
                if w.task is not None:
                    yield failed_row(task.job, f"the worker fitting it died ({w.exit_said()})")
                    w.task = None
                if todo:
                    pool.append(_Worker(ctx, w.index, self.workers))

    @staticmethod
    def _hear(w: _Worker) -> dict | None:
        try:
            if w.eof or not w.conn.poll():
                return None
            kind, row = w.conn.recv()
        except (EOFError, OSError):
            w.eof = True  # the worker has ended (or died): nothing more will come
            return None
        if kind == "ready":
            w.ready = True
            return None
        w.task = None
        return row

    def _stop(self, pool: list[_Worker]) -> list[dict]:
        """Stop every worker; the rows of the fits they were running (interrupted, or ended)."""
        for w in pool:
            w.signal(signal.SIGTERM)
        rows, deadline = [], time.monotonic() + STOP_GRACE_S
        busy = [w for w in pool if w.task is not None]
        while busy and time.monotonic() < deadline:
            wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout=1.0)
            for w in list(busy):
                task = w.task
                row = self._hear(w)
                if row is not None:
                    rows.append(row)
                if w.task is None or w.gone():
                    if w.task is not None:
                        rows.append(failed_row(task.job, "the worker fitting it died while stopping"))
                    busy.remove(w)
        return rows

    @staticmethod
    def _end(pool: list[_Worker]) -> None:
        """No worker outlives the pool: asked to leave, then made to."""
        for w in pool:
            try:
                w.conn.send(None)
            except (OSError, ValueError):
                pass
        deadline = time.monotonic() + 10.0
        for w in pool:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
            w.conn.close()
