"""Surface reconstructions for the REST API: a bounded queue, one worker at a time, progress, bounded history.

Each job runs in its own spawned, niced process: the stereo and the synthetic renderer are numpy and OpenCV
work that must hold neither the API's event loop nor its GIL (the 3D scene publishes from the same process),
and a process per job hands a 4096x4096 job's memory back when it ends, can be ended when it overruns, and
dies alone if OpenCV does. With ``spare`` (as the console runs it), from the second job on a spare worker
waits with its imports done (started as the previous job was handed out), so a job's start costs a pipe
message rather than a spawn and about 0.6 s of imports. A supervisor thread starts the workers, folds their
progress into the job table and, when one finishes, shows the surface in the scene and (when asked) sends it
to the loop as the tissue. Only then is the job ``done``, so a client that sees ``done`` also sees the new
tissue in ``/api/state``.

Every registered, metric surface is kept with its job (its scene mesh and its decimated tissue mesh), so a
finished surface can become the tissue later (:meth:`ReconstructionManager.use_as_tissue`), and a tissue mesh
set here can itself be rendered as a synthetic scene (:meth:`ReconstructionManager.current_tissue`).
"""

from __future__ import annotations

import dataclasses
import io
import math
import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from console.api.experiments import load
from console.api.jobs import BookedManager, JobBook, new_id
from console.lifetime import exit_with_parent

DEFAULT_RUNNER = "console.api.reconstructions:run_reconstruction"
#: Jobs at once: one leaves the second core of a two-core machine to the loop and the servers.
MAX_RUNNING = 1
#: Jobs waiting beyond this are refused (HTTP 429); each holds up to two 20 MB uploads.
MAX_PENDING = 3
#: Finished jobs kept for GET (and their downloads); older ones are forgotten first.
HISTORY = 16
#: ... and fewer when their downloads add up to more than this (a 4096x4096 depth map is 64 MB).
MAX_STORED_BYTES = 256 * 2**20
#: A job still running this long after its worker started it is ended and failed: one stuck job must not
#: block the queue. Starting a worker (spawn, imports) counts separately, against STARTUP_TIMEOUT_S.
JOB_TIMEOUT_S = 600.0
STARTUP_TIMEOUT_S = 60.0
#: Workers run at this niceness so the loop process keeps its rate.
WORKER_NICE = 10
#: A worker reports progress at most this often (s).
PROGRESS_EVERY_S = 0.1
#: The tissue the slave touches is decimated to at most this many triangles (~2 mm apart across the view):
#: the loop builds its search trees inside a tick (~40 ms) and queries them twice a tick, at a cost that
#: grows with the triangles near the tool (0.5 ms at this size, 2 ms at 20 k, far from the surface).
TISSUE_MAX_TRIANGLES = 4_000
#: Each reconstructed surface is shown in the scene under this name and its job's id:
#: ``reconstruction-<id>`` (the browser's Reconstruction tab lists them and shows or hides each).
SCENE_NAME = "reconstruction"
#: How long the loop may take to accept the tissue mesh (it builds the search trees first).
TISSUE_CALL_TIMEOUT_S = 5.0

#: Tissue meshes set by this manager remembered by name, so a synthetic scene can render them.
TISSUES_KEPT = 4
#: Where a synthetic job's stages end in its progress: the scene, the two renders (the march reports
#: inside them), the stereo, the meshes. Measured at 640x480 on two cores: 0.4 s, 2.8 s, 0.05 s, 0.1 s.
SYNTHETIC_STAGES = {"scene": 0.10, "render": 0.85, "stereo": 0.93}

#: ``on_surface(name, mesh)``: show a vertex-coloured ``trimesh.Trimesh`` given in the fulcrum frame.
SurfaceCallback = Callable[[str, Any], Any]


def scene_name(job_id: str) -> str:
    """The scene node name of a job's surface."""
    return f"{SCENE_NAME}-{job_id}"


@dataclass
class Job:
    id: str
    source: str
    params: dict[str, Any]
    created_s: float
    spec: dict[str, Any] | None = field(default=None, repr=False)  # the worker's input, dropped once started
    status: str = "queued"
    progress: float = 0.0
    stage: str | None = "queued"
    started_s: float | None = None
    finished_s: float | None = None
    error: str | None = None
    out: dict[str, Any] = field(default_factory=dict)  # stats, mesh, depth, pose, scene, tissue
    files: dict[str, bytes] = field(default_factory=dict, repr=False)  # "mesh.ply", "depth.npy"
    proc: Any = field(default=None, repr=False)
    deadline: float = math.inf
    #: Registered metric results only: (vertices, faces, colours) as shown, (vertices, faces) decimated.
    surface: Any = field(default=None, repr=False)
    tissue_arrays: Any = field(default=None, repr=False)

    def public(self) -> dict[str, Any]:
        own = ("id", "status", "progress", "stage", "source", "created_s", "started_s", "finished_s", "error")
        out = {k: self.out.get(k) for k in ("stats", "mesh", "depth", "pose", "scene", "tissue")}
        return {**{k: getattr(self, k) for k in own}, "params": dict(self.params), **out}

    @property
    def finished(self) -> bool:
        return self.status in ("done", "failed")

    @property
    def stored_bytes(self) -> int:
        return sum(len(b) for b in self.files.values())


class NotReady(RuntimeError):
    pass


class NotUsable(RuntimeError):
    """A finished reconstruction that cannot be what was asked (not registered, not metric), or a loop
    that refused it; the message says which."""


class ReconstructionManager(BookedManager):
    """Submit and watch reconstructions. Thread-safe; the supervisor starts on the first submit.

    ``loop`` (``call(command)``) receives the tissue mesh of a job that asks for it; ``on_surface`` shows
    each registered result in the 3D scene. Either may be None (no loop: tissue refused; no scene: not shown).
    """

    def __init__(
        self,
        loop: Any = None,
        *,
        on_surface: SurfaceCallback | None = None,
        runner: str = DEFAULT_RUNNER,
        max_pending: int = MAX_PENDING,
        history: int = HISTORY,
        max_stored_bytes: int = MAX_STORED_BYTES,
        job_timeout_s: float = JOB_TIMEOUT_S,
        spare: bool = False,
    ):
        self.loop, self.on_surface, self.runner = loop, on_surface, runner
        #: Keep a spare worker waiting with its imports done, from the second job on (the console does).
        self.keeps_spare = spare
        self.job_timeout_s = job_timeout_s
        self._book: JobBook[Job] = JobBook(
            "reconstructions", max_pending=max_pending, history=history, finished=lambda j: j.finished,
            weight=lambda j: j.stored_bytes, max_weight=max_stored_bytes, waiting="waiting",
            retry_hint="; poll them and retry",
        )  # fmt: skip
        self._lock = self._book.lock
        self._running: dict[str, Job] = {}
        self._ctx = mp.get_context("spawn")
        #: A worker started ahead, its imports done, waiting on its pipe for the next job (after a first
        #: job: a console that never reconstructs keeps no idle process).
        self._spare: tuple[Any, Any] | None = None
        self._q: Any = None
        self._supervisor: threading.Thread | None = None
        self._closed = threading.Event()
        self._tissues: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def max_stored_bytes(self) -> int:
        return self._book.max_weight

    # jobs ------------------------------------------------------------------------------------------
    def submit(self, source: str, spec: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            if self._closed.is_set():
                raise RuntimeError("the reconstruction manager is closed")
            job = Job(new_id(), source, dict(params), time.time(), spec=spec)
            self._book.add(job)
            if self._supervisor is None:
                self._q = self._ctx.Queue()
                self._supervisor = threading.Thread(
                    target=self._supervise, daemon=True, name="reconstructions"
                )
                self._supervisor.start()
            return job.public()

    def _done(self, job_id: str):
        """The job (None if unknown) once it is done; NotReady, saying why, before. Under the lock."""
        job = self._book.jobs.get(job_id)
        if job is not None and job.status != "done":
            why = f": {job.error}" if job.error else "; poll it until its status is done"
            raise NotReady(f"reconstruction {job_id} is {job.status}{why}")
        return job

    def download(self, job_id: str, name: str) -> bytes | None:
        """A finished job's file (``mesh.ply``, ``depth.npy``); None for an unknown job, NotReady before."""
        with self._lock:
            job = self._done(job_id)
            return None if job is None else job.files[name]

    def close(self, timeout_s: float = 5.0) -> None:
        self._closed.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout_s)
        with self._lock:
            running, self._running = list(self._running.values()), {}
            waiting = [self._book.jobs[i] for i in self._book.pending]
            self._book.pending.clear()
            for job in running + waiting:
                job.spec = None
                self._fail(job, "the console shut down before this reconstruction finished")
        spare, self._spare = self._spare, None
        if spare is not None:
            spare[1].close()  # the spare reads EOF and ends; terminated too, in case it is still importing
            spare[0].terminate()
            spare[0].join(timeout_s)
        for proc in (job.proc for job in running if job.proc is not None):
            proc.terminate()
            proc.join(timeout_s)

    # supervisor ------------------------------------------------------------------------------------
    def _supervise(self) -> None:
        while not self._closed.is_set():
            self._start_pending()
            self._drain(timeout_s=0.1)
            self._check_workers()

    def _start_pending(self) -> None:
        while True:
            with self._lock:
                if len(self._running) >= MAX_RUNNING or self._closed.is_set():
                    return
                job = self._book.next_pending()
                if job is None:
                    return
                spec, job.spec = job.spec, None
                job.status, job.stage, job.started_s = "running", "starting the worker", time.time()
                job.deadline = time.monotonic() + STARTUP_TIMEOUT_S
                self._running[job.id] = job
            # Started outside the lock: spawning takes ~0.1 s, which GETs should not wait for.
            job.proc = self._hand_to_spare(job.id, spec)
            if job.proc is None:
                job.proc = self._ctx.Process(
                    target=_work,
                    args=(self.runner, job.id, spec, self._q, os.getpid()),
                    daemon=True,
                    name=f"rec-{job.id}",
                )
                job.proc.start()
            self._start_spare()

    def _hand_to_spare(self, job_id: str, spec: dict[str, Any]):
        """The spare worker, given this job (None: there is no live spare)."""
        spare, self._spare = self._spare, None
        if spare is None:
            return None
        proc, conn = spare
        try:
            if proc.exitcode is None:
                conn.send((job_id, spec))
                return proc
        except (OSError, ValueError):
            pass
        finally:
            conn.close()
        proc.terminate()
        return None

    def _start_spare(self) -> None:
        if not self.keeps_spare or self._spare is not None or self._closed.is_set():
            return
        mine, theirs = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=_standby, args=(self.runner, theirs, self._q, os.getpid()), daemon=True, name="rec-spare"
        )
        proc.start()
        theirs.close()
        self._spare = (proc, mine)

    def _drain(self, timeout_s: float) -> None:
        """Handle every message waiting, the first one awaited up to ``timeout_s``."""
        wait = timeout_s
        while True:
            try:
                job_id, kind, payload = self._q.get(timeout=wait) if wait > 0 else self._q.get_nowait()
            except (queue.Empty, EOFError, OSError, ValueError):
                return
            wait = 0.0
            with self._lock:
                job = self._running.get(job_id)
                if job is None:
                    continue
                if kind == "started":
                    job.deadline = time.monotonic() + self.job_timeout_s
                    continue
                if kind == "progress":
                    fraction, stage = payload
                    job.progress = max(job.progress, min(1.0, max(0.0, float(fraction))))
                    job.stage = stage
                    continue
                del self._running[job_id]
            if kind == "done":
                self._complete(job, payload)
            else:
                with self._lock:
                    self._fail(job, str(payload))

    def _check_workers(self) -> None:
        with self._lock:
            jobs = list(self._running.values())
        for job in jobs:
            if job.proc is None:
                continue
            if job.proc.exitcode is not None:
                self._drain(timeout_s=0.5)  # its last message may still be in the pipe
                with self._lock:
                    if self._running.pop(job.id, None) is not None:
                        self._fail(job, f"the reconstruction worker died (exit code {job.proc.exitcode})")
            elif time.monotonic() > job.deadline:
                job.proc.terminate()
                with self._lock:
                    if self._running.pop(job.id, None) is not None:
                        self._fail(job, f"ended: no result within {self.job_timeout_s:g} s")

    def _complete(self, job: Job, result: dict[str, Any]) -> None:
        """Show the surface and hand it to the loop (outside the lock: both may take a while), then done."""
        refusal = result.get("scene_refusal")
        surface, tissue_arrays = result.pop("scene_mesh", None), result.pop("tissue_mesh", None)
        scene = self._show(scene_name(job.id), surface, refusal)
        tissue = self._tissue(job, tissue_arrays, refusal) if job.params.get("use_as_tissue") else None
        with self._lock:
            job.surface, job.tissue_arrays = surface, tissue_arrays
            job.files = {"mesh.ply": result["ply"], "depth.npy": result["depth_npy"]}
            job.out = {k: result.get(k) for k in ("stats", "mesh", "depth", "pose")}
            job.out.update(scene=scene, tissue=tissue)
            job.status, job.progress, job.stage, job.finished_s = "done", 1.0, "done", time.time()
            self._book.trim()

    def _show(self, name: str, arrays, refusal: str | None) -> dict[str, Any]:
        out: dict[str, Any] = {"shown": False, "name": name, "error": None}
        if arrays is None:
            out["error"] = refusal or "the surface is not registered in the robot frame"
        elif self.on_surface is None:
            out["error"] = "no 3D scene is attached to this API"
        else:
            import trimesh

            vertices, faces, colors = arrays
            mesh = trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)
            try:
                self.on_surface(name, mesh)
                out["shown"] = True
            except Exception as exc:  # the scene is a view: its failure must not fail the reconstruction
                out["error"] = f"{type(exc).__name__}: {exc}"
        return out

    def _tissue(self, job: Job, arrays, refusal: str | None) -> dict[str, Any]:
        name = f"reconstruction {job.id}"
        out = {"applied": False, "name": name, "triangles": 0, "revision": None, "error": refusal}
        if arrays is None or self.loop is None:
            out["error"] = refusal or "no loop is attached to this API"
            return out
        from console.sim.commands import SetTissueMesh

        out["triangles"] = len(arrays[1])
        try:
            reply = self.loop.call(SetTissueMesh(*arrays, name), timeout_s=TISSUE_CALL_TIMEOUT_S)
        except Exception as exc:  # LoopError (refused, timeout) or a loop that is gone
            out["error"] = f"the loop refused the tissue mesh: {exc}"
            return out
        out["applied"] = True
        out["revision"] = reply.get("revision") if isinstance(reply, dict) else None
        with self._lock:
            self._tissues[name] = arrays
            while len(self._tissues) > TISSUES_KEPT:
                del self._tissues[next(iter(self._tissues))]
        return out

    # surfaces and the tissue -------------------------------------------------------------------------
    def surface(self, job_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """A done job's surface as shown (fulcrum frame: vertices, faces, RGB), None if it has none."""
        with self._lock:
            job = self._book.jobs.get(job_id)
            return None if job is None or job.status != "done" else job.surface

    def use_as_tissue(self, job_id: str) -> dict[str, Any] | None:
        """Make a done job's surface (decimated) the slave's tissue: its public record with ``tissue`` set,
        None for an unknown job. Raises NotReady before it is done, NotUsable when it has no registered,
        metric surface or the loop refuses it (the tissue is then unchanged)."""
        with self._lock:
            job = self._done(job_id)
            if job is None:
                return None
            arrays, refusal = job.tissue_arrays, (job.out.get("scene") or {}).get("error")
        if arrays is None:
            raise NotUsable(f"reconstruction {job_id} cannot be the tissue: {refusal or 'no surface'}")
        out = self._tissue(job, arrays, None)
        if not out["applied"]:
            raise NotUsable(str(out["error"]))
        with self._lock:
            job.out["tissue"] = out
            return job.public()

    def current_tissue(self, tissue: dict[str, Any] | None = None) -> dict[str, Any]:
        """The tissue a snapshot describes (``tissue``, by default the attached loop's now), a mesh set by
        this manager with its vertices and faces added. Raises ValueError for a tissue that cannot be
        rendered (no loop, a mesh this manager did not set)."""
        if tissue is None:
            if self.loop is None:
                raise ValueError("no loop is attached: there is no tissue to render")
            tissue = self.loop.snapshot().get("tissue")
        tissue = dict(tissue or {})
        if tissue.get("kind") == "mesh":
            with self._lock:
                arrays = self._tissues.get(str(tissue.get("name")))
            if arrays is None:
                raise ValueError(
                    f"the tissue is the mesh {tissue.get('name')!r}, which this console cannot render: "
                    "restore the default tissue, or ask for the generated scene (synthetic.scene)"
                )
            tissue.update(vertices_m=arrays[0], faces=arrays[1])
        from console.vision.tissue_scene import surface_of

        surface_of(tissue)  # a tissue the worker could not rebuild is refused now, not in the worker
        return tissue

    def restore_default_tissue(self) -> dict[str, Any]:
        """The world's default tissue again (the loop's answer: ``tissue``, ``revision``)."""
        if self.loop is None:
            raise NotUsable("no loop is attached to this API")
        from console.sim.commands import RestoreDefaultTissue

        return self.loop.call(RestoreDefaultTissue(), timeout_s=TISSUE_CALL_TIMEOUT_S)

    def _fail(self, job: Job, error: str) -> None:
        """(lock held)"""
        job.status, job.stage, job.error, job.finished_s = "failed", "failed", error, time.time()
        self._book.trim()  # the newest finished stays, whatever its size, so that it can be downloaded


# worker side -----------------------------------------------------------------------------------------
#: What a spare worker imports before its job comes: the reconstruction's own modules (about 0.6 s of a
#: job's start on the development machine).
WARM_MODULES = ("cv2", "trimesh", "console.vision.dense", "console.vision.scope_frame",
                "console.vision.tissue_scene", "console.vision.surface")  # fmt: skip


def _standby(runner: str, conn, q, parent_pid: int) -> None:
    """A spare worker: its imports done ahead, it waits for one job on ``conn`` and runs it as :func:`_work`
    (a closed pipe: no job, it ends)."""
    import importlib

    exit_with_parent(parent_pid)
    load(runner)
    if runner == DEFAULT_RUNNER:
        for name in WARM_MODULES:
            importlib.import_module(name)
    try:
        job_id, spec = conn.recv()
    except (EOFError, OSError):
        return
    finally:
        conn.close()
    _work(runner, job_id, spec, q, parent_pid)


def _work(runner: str, job_id: str, spec: dict[str, Any], q, parent_pid: int) -> None:
    exit_with_parent(parent_pid)  # a console killed outright leaves no worker behind
    try:
        os.nice(WORKER_NICE)
    except OSError:
        pass
    q.put((job_id, "started", None))
    last = [0.0, None]

    def progress(fraction: float, stage: str) -> None:
        now = time.monotonic()
        if stage != last[1] or now - last[0] >= PROGRESS_EVERY_S:  # a new stage is always worth a message
            last[:] = now, stage
            q.put((job_id, "progress", (float(fraction), str(stage))))

    try:
        result = load(runner)(spec, progress)
    except ValueError as exc:  # ReconstructionError included: its message is for the user
        q.put((job_id, "failed", str(exc)))
    except Exception as exc:
        q.put((job_id, "failed", f"{type(exc).__name__}: {exc}"))
    else:
        q.put((job_id, "done", result))
    q.close()
    q.join_thread()  # the result is in the pipe before the process ends


def decode_image(data: bytes) -> np.ndarray | None:
    """BGR uint8 of an encoded image (as :func:`console.vision.load_image` reads files), or None."""
    import cv2

    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def run_reconstruction(spec: dict[str, Any], progress: Callable[[float, str], None]) -> dict[str, Any]:
    """The worker's job: images (decoded, or rendered by the synthetic scope) in, mesh, depth and stats out.

    ``spec`` is what the route checked: ``source`` "upload" (``image1``, ``image2`` bytes, ``intrinsics``
    JSON, ``motion`` JSON or None, ``baseline_m``, ``T_fulcrum_cam`` or None) or "synthetic" (``seed``,
    ``size``, ``baseline_m``, ``scene``: "tissue" with the loop's ``tissue``, or "generated"), and
    ``method``, ``measure``, ``depth_range_m``, ``use_as_tissue``."""
    from console.vision import Intrinsics, Motion, reconstruct
    from console.vision.pipeline import SCALE_UNKNOWN

    t0 = time.perf_counter()
    timing: dict[str, float] = {}
    truth = None
    kw_rig: dict[str, Any] = {}
    if spec["source"] in ("synthetic", "scope"):
        make = _synthetic_pair if spec["source"] == "synthetic" else _scope_pair
        pair = make(spec, progress)
        img1, img2, intr, motion = pair.image1, pair.image2, pair.intrinsics, pair.motion
        T, baseline_m, truth = pair.view1.T_fulcrum_cam, None, (pair.view1.depth_m, pair.covisible1)
        timing["render_s"] = time.perf_counter() - t0
        start, end = SYNTHETIC_STAGES["render"], SYNTHETIC_STAGES["stereo"]
    else:
        img1, img2 = decode_image(spec["image1"]), decode_image(spec["image2"])
        intr = Intrinsics.from_json(spec["intrinsics"])
        if spec.get("intrinsics2") is not None:
            kw_rig["intrinsics2"] = Intrinsics.from_json(spec["intrinsics2"])
        motion = None if spec["motion"] is None else Motion.from_json(spec["motion"])
        T = None if spec["T_fulcrum_cam"] is None else np.asarray(spec["T_fulcrum_cam"], float)
        baseline_m, start, end = spec["baseline_m"], 0.05, 0.9
    near_far = spec.get("depth_range_m")
    kw = {"method": spec["method"], "measure": spec["measure"], "baseline_m": baseline_m}
    kw["depth_range_m"] = None if near_far is None else tuple(near_far)
    say = lambda f, stage: progress(start + (end - start) * f, "mesh" if stage == "done" else stage)  # noqa: E731
    rec = reconstruct(img1, img2, intr, motion, progress=say, **kw, **kw_rig)
    progress(end + 0.02, "mesh")
    t1 = time.perf_counter()
    scale_known = rec.scale_source != SCALE_UNKNOWN
    mesh = rec.mesh(T_fulcrum_cam=T)
    ply = mesh.export(file_type="ply")
    buf = io.BytesIO()
    np.save(buf, np.asarray(rec.depth_m, dtype=np.float32))
    out: dict[str, Any] = {"ply": ply, "depth_npy": buf.getvalue()}
    if not scale_known:
        out["scene_refusal"] = "scale unknown (no motion, no baseline_m): the surface is in baselines"
    elif T is None:
        out["scene_refusal"] = "no laparoscope pose given: the surface is not registered in the robot frame"
    else:
        colors = np.asarray(mesh.visual.vertex_colors)[:, :3]
        out["scene_mesh"] = (np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32), colors)
        # Kept with the job whether or not asked for now: the surface can become the tissue later.
        tissue = rec.mesh(T_fulcrum_cam=T, max_triangles=TISSUE_MAX_TRIANGLES)
        out["tissue_mesh"] = (np.asarray(tissue.vertices, float), np.asarray(tissue.faces, np.int64))
    timing.update({k: v for k, v in rec.stats["timing"].items() if k != "total_s"})
    timing.update(reconstruct_s=rec.stats["timing"]["total_s"], mesh_s=time.perf_counter() - t1)
    timing["total_s"] = time.perf_counter() - t0
    out["stats"] = _plain(_stats(rec, scale_known, timing, truth))
    frame = "camera1" if T is None else "fulcrum"
    out["mesh"] = {"vertices": len(mesh.vertices), "triangles": len(mesh.faces), "frame": frame}
    out["depth"] = {"shape": list(rec.depth_m.shape), "dtype": "float32", "frame": "camera1"}
    if T is not None:
        out["pose"] = {"source": spec.get("pose_source", "synthetic scope"), "T_fulcrum_cam": T.tolist()}
        if spec["source"] in ("synthetic", "scope"):
            out["pose"]["scope_joints"] = dataclasses.asdict(pair.joints1)
    return out


def _synthetic_pair(spec: dict[str, Any], progress: Callable[[float, str], None]):
    """The synthetic job's pair: the loop's tissue from the default scope pose (``scene`` "tissue", the
    tissue in ``spec["tissue"]``), or the generated organ 60-110 mm beyond a lens 120 mm in."""
    from console.vision import synthetic_pair
    from console.vision.synthetic import make_tissue

    progress(0.0, "building the synthetic scene")
    if spec.get("scene", "generated") == "tissue":
        from console.vision.tissue_scene import DEFAULT_SCOPE_JOINTS, tissue_scene

        scene, insertion_m = tissue_scene(spec["tissue"], spec["seed"]), DEFAULT_SCOPE_JOINTS.insertion_m
    else:
        scene, insertion_m = make_tissue(spec["seed"], lens_depth_m=0.12), 0.12
    lo, hi = SYNTHETIC_STAGES["scene"], SYNTHETIC_STAGES["render"]
    progress(lo, "rendering the synthetic scene")
    w, h = spec["size"]
    return synthetic_pair(
        spec["seed"], width_px=w, height_px=h, baseline_m=spec["baseline_m"], insertion_m=insertion_m,
        scene=scene, progress=lambda f: progress(lo + (hi - lo) * f, "rendering the synthetic scene"),
    )  # fmt: skip


def _scope_pair(spec: dict[str, Any], progress: Callable[[float, str], None]):
    """The scope job's pair (``console.api.scope_reconstruction.scope_job``): the tissue's scene, then the
    two views at the spec's poses (imports only the vision code: a worker starts faster)."""
    from console.vision.scope import ScopeJoints
    from console.vision.scope_frame import scope_pair
    from console.vision.tissue_scene import tissue_scene

    progress(0.0, "building the tissue's scene")
    scene = tissue_scene(spec["tissue"], spec["albedo_seed"])
    lo, hi = SYNTHETIC_STAGES["scene"], SYNTHETIC_STAGES["render"]
    stage = "rendering the scope's two views"
    progress(lo, stage)
    T1, T2 = (np.asarray(T, float) for T in spec["poses"])
    q1, q2 = (ScopeJoints(**q) for q in spec["joints"])
    return scope_pair(
        scene, (T1, T2), (q1, q2), (spec["size"][0], spec["size"][1]), fov_deg=spec["fov_deg"],
        seed=spec["seed"], progress=lambda f: progress(lo + (hi - lo) * f, stage),
    )  # fmt: skip


def _stats(rec, scale_known: bool, timing: dict[str, float], truth) -> dict[str, Any]:
    d = rec.depth_m[rec.valid]
    unit = "m" if scale_known else "baseline"
    stats: dict[str, Any] = {
        "method": rec.method, "scale_source": rec.scale_source, "scale_known": scale_known,
        "density": rec.density, "valid_pixels": int(rec.valid.sum()), "timing_s": timing,
        "textured_fraction": rec.stats.get("textured_fraction"),
        "depth": {"unit": unit, "min": d.min(), "median": np.median(d), "max": d.max()},
        "depth_search_range": {"unit": unit, "near_far": rec.stats["depth_range_m"]},
        "baseline_m": rec.motion.baseline_m if scale_known else None,
    }  # fmt: skip
    keys = ("measure", "measured_fraction", "interpolated_fraction", "motion_estimate")
    stats.update({k: rec.stats[k] for k in keys if k in rec.stats})
    if "motion_estimate" in rec.stats:
        stats["motion"] = rec.motion.to_json()  # the estimated one, in units of the scale source
    if truth is not None:
        # The synthetic scene knows its depth: the error over pixels both views see, as VISION.md reports it.
        gt, covisible = truth
        ok = rec.valid & covisible & np.isfinite(gt)
        err = np.abs(rec.depth_m[ok] - gt[ok])
        mae, p95 = (err.mean(), np.percentile(err, 95)) if err.size else (None, None)
        stats["truth"] = {"depth_mae_m": mae, "depth_p95_error_m": p95, "compared_pixels": int(ok.sum())}
    return stats


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars and arrays to Python, NaN and infinity to None (JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
