"""Ray workers of a batch (``diffhair fit-batch --ray auto|ADDRESS``; ``pip install 'diffhair[ray]'``).

Each worker is a Ray actor that fits one drawing at a time and keeps its compiled programs
between drawings, as a local worker does (fit/workers.py). ``auto`` starts a Ray runtime on
this machine for the batch and stops it at the end; an address joins a running cluster (the
nodes need diffhair installed) and leaves it running.

The results land in the batch's output folder either way. A worker that sees that folder (this
machine, or a cluster on a shared file system: it finds the batch's token file there) fits
straight into it, checkpoints included. One that does not is sent the drawing (and its mask and
checkpoint, where they exist) and sends back the files of its folder, which are written here.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import time
import uuid
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Iterator

from diffhair.errors import DiffhairError
from diffhair.io import atomic_write_bytes

from .batch import BatchInterrupted, Task, failed_row, run_task, worker_environment
from .workers import STOP_GRACE_S, cores_for

TOKEN = ".diffhair-batch-token"


def _ray():
    try:
        import ray
    except ImportError:
        raise DiffhairError("--ray: Ray is not installed (pip install 'diffhair[ray]')") from None
    return ray


class FitActor:
    """A Ray worker (made a Ray actor class by :func:`_actor_class`)."""

    def __init__(self, cores: list[int] | None, token_file: str, token: str):
        worker_environment(cores)
        try:
            self.shared = Path(token_file).read_text() == token
        except OSError:
            self.shared = False

    def sees_output(self) -> bool:
        return self.shared

    def fit(self, task: Task, inputs: dict | None) -> tuple[dict, dict]:
        """The row of ``task``, and (without a shared folder) its folder's files by name."""
        from diffhair.runtime import release_compiled_near_map_limit

        try:
            if inputs is None:
                return run_task(task), {}
            return _fit_elsewhere(task, inputs)
        finally:
            release_compiled_near_map_limit()

    def stop(self) -> None:
        """Interrupt the fit under way at its next step (it writes its checkpoint)."""
        from diffhair import stop

        stop.request()


def _fit_elsewhere(task: Task, inputs: dict) -> tuple[dict, dict]:
    """Fit from the inputs sent, in a scratch folder; its files sent back."""
    scratch = Path(tempfile.mkdtemp(prefix="diffhair-batch-"))
    try:
        drawing = scratch / inputs["drawing"][0]
        drawing.write_bytes(inputs["drawing"][1])
        options = task.options
        if inputs.get("hair_mask"):
            mask = scratch / ("mask-" + inputs["hair_mask"][0])
            mask.write_bytes(inputs["hair_mask"][1])
            options = replace(options, hair_mask=str(mask))
        folder = scratch / "out"
        folder.mkdir()
        for name, data in inputs.get("folder", {}).items():
            (folder / name).write_bytes(data)
        row = run_task(replace(task, job=replace(task.job, path=str(drawing)), options=options, folder=str(folder)))
        row["path"] = task.job.path
        return row, {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _inputs(task: Task) -> dict:
    """What a worker that does not see the output folder needs of ``task``."""
    folder = Path(task.folder)
    sent = {"drawing": (Path(task.job.path).name, Path(task.job.path).read_bytes())}
    if task.options.hair_mask:
        sent["hair_mask"] = (Path(task.options.hair_mask).name, Path(task.options.hair_mask).read_bytes())
    if folder.is_dir():  # an interrupted fit's checkpoint and style: the worker resumes from them
        sent["folder"] = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    return sent


def _write_back(folder: Path, files: dict) -> None:
    """A worker's files into the drawing's folder, the report last (fit/report.py: a folder with
    a report holds a complete fit)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in sorted(files, key=lambda n: n == "report.json"):
        atomic_write_bytes(folder / name, files[name])


class RayPool:
    def __init__(self, workers: int, address: str, out: Path, log=print, gpus_per_worker: float = 0.0):
        self.workers, self.address, self.out, self.log = workers, address, out, log
        self.gpus = gpus_per_worker

    def run(self, tasks: list[Task]) -> Iterator[dict]:
        ray = _ray()
        local = self.address == "auto"
        started = self._connect(ray, local)
        token_file = self.out / TOKEN
        token = uuid.uuid4().hex
        token_file.write_text(token)
        # On GPU workers: Ray gives each its own device (CUDA_VISIBLE_DEVICES), and JAX must not
        # take 75 % of that device's memory up front (its default) when it shares it.
        env = {"XLA_PYTHON_CLIENT_PREALLOCATE": "false", "JAX_PLATFORMS": ""} if self.gpus else {}
        actor_class = ray.remote(num_cpus=1, num_gpus=self.gpus, max_concurrency=2,
                                 runtime_env={"env_vars": env} if env else None)(FitActor)
        n = min(self.workers, len(tasks))
        actors = [actor_class.remote(cores_for(i, n) if local else None, str(token_file), token) for i in range(n)]
        busy: dict = {}  # ObjectRef -> (actor, task)
        try:
            shared = ray.get([a.sees_output.remote() for a in actors])
            if not all(shared):
                self.log(f"{shared.count(False)} of {n} Ray workers do not see {self.out}: they are sent the "
                         f"drawings, and send back the fits")
            yield from self._serve(ray, actor_class, actors, dict(zip(actors, shared)), deque(tasks), busy,
                                   (str(token_file), token))
        except KeyboardInterrupt:
            raise BatchInterrupted(self._stop(ray, busy)) from None
        finally:
            for a in actors + [a for a, _ in busy.values()]:
                ray.kill(a)
            if started:
                ray.shutdown()
            token_file.unlink(missing_ok=True)

    def _connect(self, ray, local: bool) -> bool:
        """Start (``auto``) or join a Ray runtime; whether this call started it. Ray's own
        signal handlers are put back to diffhair's, so a stop is one as everywhere else."""
        if ray.is_initialized():
            return False
        handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        cpus = max(self.workers, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)
        kwargs = dict(include_dashboard=False, log_to_driver=False, logging_level="warning")
        try:
            if local:
                ray.init(address="local", num_cpus=cpus, **kwargs)
            else:
                ray.init(address=self.address, **kwargs)
        except ConnectionError as e:
            raise DiffhairError(f"--ray {self.address}: cannot join the Ray cluster ({e})") from None
        finally:
            for s, h in handlers.items():
                signal.signal(s, h)
        return True

    def _serve(self, ray, actor_class, actors, shared: dict, todo: deque, busy: dict, token) -> Iterator[dict]:
        idle = list(actors)
        warm = False  # as fit/workers.py: one fit at a time until the first has filled the compile cache
        while todo or busy:
            while idle and todo and (warm or not busy):
                actor, task = idle.pop(), todo.popleft()
                try:
                    inputs = None if shared[actor] else _inputs(task)
                except OSError as e:
                    idle.append(actor)
                    yield failed_row(task.job, f"{task.job.path}: cannot read it to send it ({e.strerror or e})")
                    continue
                busy[actor.fit.remote(task, inputs)] = (actor, task)
            done, _ = ray.wait(list(busy), num_returns=1)
            for ref in done:
                actor, task = busy.pop(ref)
                row = self._collect(ray, ref, task)
                if row.get("_dead"):
                    row.pop("_dead")
                    actor = actor_class.remote(None, *token)  # another in its place
                    actors.append(actor)
                    shared[actor] = ray.get(actor.sees_output.remote())
                idle.append(actor)
                warm = warm or row["status"] == "done"
                yield row

    @staticmethod
    def _collect(ray, ref, task: Task) -> dict:
        try:
            row, files = ray.get(ref)
        except ray.exceptions.RayActorError as e:
            row = failed_row(task.job, f"the Ray worker fitting it died ({str(e).splitlines()[0][:160]})")
            row["_dead"] = True
            return row
        except ray.exceptions.RayError as e:
            return failed_row(task.job, f"Ray: {str(e).splitlines()[0][:200]}")
        if files:
            _write_back(Path(task.folder), files)
        return row

    def _stop(self, ray, busy: dict) -> list[dict]:
        """Ask every busy worker to stop; the rows of their fits (interrupted, or ended), as
        they come within the grace time."""
        for actor, _ in busy.values():
            actor.stop.remote()
        rows, deadline = [], time.monotonic() + STOP_GRACE_S
        while busy and time.monotonic() < deadline:
            done, _ = ray.wait(list(busy), num_returns=1, timeout=max(0.1, deadline - time.monotonic()))
            for ref in done:
                _, task = busy.pop(ref)
                row = self._collect(ray, ref, task)
                row.pop("_dead", None)
                rows.append(row)
        return rows
