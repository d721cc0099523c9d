"""The map layer: map sessions a robot streams posed depth frames into, with no HTTP in it.

A map is a row of the store's ``maps`` table (owner, counts, the options it
was opened with, a summary of its scene) and a folder of files::

    <data_dir>/maps/<id>/
        .lock            flock(2): one append (or export snapshot, or removal) at a time
        state.bin        MapState.to_bytes(): the fused map (bounded size)
        scene.json       the current scene (absent until structure is found)
        views/<frames>/  an export snapshot: scene.json, result.npz, exports/;
                         immutable once in place, removed when stale and unused

An append (:meth:`Maps.append`) runs in the request's thread: no job queue
and no child process, so its cost is the decode, ``MapState.append``, the
scene's file when it changed and the row. The state file (``to_bytes``,
10-15 ms for a kitchen) is written by a writer thread after the answer,
with the map's lock still held, which the writer then lets go: the next
request on the map waits for it, in any process. The frame is decoded in this process with the
uploads' :class:`~core.readers.ReadLimits` (checked from the header before
decoding). Appends to one map are serialised by an exclusive ``flock`` on
its lock file, which also holds between API processes sharing the data
folder (the distributed mode); each process keeps the states it used last
in memory (``map_cache``) and reads ``state.bin`` again only when another
process appended meanwhile. Files are replaced atomically (tmp +
``os.replace``), so a reader never sees half a state, scene or export.

Exports go the way a job's do (``Executor.export``: a child process renders
``load_result`` of a folder): the map's reconstruction at its current frame
count is written once to ``views/<frames>/``, and exports of it are cached
there. A view is held with a shared ``flock`` while it is exported from, and
removed (when a newer one exists) only by whoever gets it exclusively, so a
slow export never blocks an append and never loses its files.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import fcntl
import hashlib
import json
import logging
import math
import os
import re
import shutil
import threading
import time
import uuid
from collections import OrderedDict, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from manhattan_mesh.core.camera import Intrinsics, get_camera_preset
from manhattan_mesh.core.contract import scene_to_json
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.readers import ReadLimits, read_input
from manhattan_mesh.core.scene import Scene
from manhattan_mesh.core.sequence import check_pose
from manhattan_mesh.exporters.base import ExportOptions, file_name, media_type
from manhattan_mesh.exporters.registry import get_exporter
from manhattan_mesh.service import worker
from manhattan_mesh.service.forms import parse_upload_form
from manhattan_mesh.service.jobs import Executor
from manhattan_mesh.service.settings import Settings
from manhattan_mesh.service.store import MapRecord, SqlJobStore, StoreUnavailable

if TYPE_CHECKING:
    from manhattan_mesh.core.fusion import MapState

logger = logging.getLogger(__name__)

LOCK_FILE = ".lock"
STATE_FILE = "state.bin"
VIEWS_DIR = "views"
#: A folder under ``maps/`` with no row, older than this, is a crash's leftover (s).
ORPHAN_AGE_S = 3600.0
#: Longest pause of the sweeper between two looks, s.
SWEEP_MAX_S = 60.0


# --- what can go wrong (the router gives each its status) ---------------------------


class MapNotFound(Exception):
    """No such map for this caller (404); also one removed while a request waited."""

    def __init__(self, map_id: str) -> None:
        super().__init__(map_id)
        self.map_id = map_id


class MapLimit(Exception):
    """The caller holds ``limit`` maps already (409)."""

    def __init__(self, limit: int) -> None:
        super().__init__(limit)
        self.limit = limit


class MapFrameLimit(Exception):
    """The map holds ``limit`` frames already (409)."""

    def __init__(self, map_id: str, limit: int) -> None:
        super().__init__(map_id)
        self.map_id, self.limit = map_id, limit


class MapEmpty(Exception):
    """An export of a map with no structure yet (409)."""

    def __init__(self, record: MapRecord) -> None:
        super().__init__(record.id)
        self.record = record


class MapBusy(Exception):
    """Another request held the map's lock for ``seconds`` (503)."""

    def __init__(self, map_id: str, seconds: float) -> None:
        super().__init__(map_id)
        self.map_id, self.seconds = map_id, seconds


# --- small pieces ---------------------------------------------------------------------


def parse_map_request(body: object) -> dict[str, Any]:
    """The JSON body of ``POST /v1/maps`` as a validated map request.

    The fields are the upload form's (``service.forms``): reading options
    (``intrinsics`` as ``"fx,fy,cx,cy"`` or four numbers, ``camera``,
    ``depth_scale``, ``depth_encoding``, ``input_format``), core parameters
    by name, or all of them as one ``params`` object. Returns ``{"read":
    {...}, "params": {...}}``. Raises InvalidInput (422).
    """
    if not isinstance(body, dict):
        raise InvalidInput(f"expected a JSON object of reading options and parameters, got "
                           f"{type(body).__name__}")
    if "gravity" in body:
        raise InvalidInput("a map takes no gravity: each frame's pose (camera to world) "
                           "says where the camera was, and the map finds up from them")
    fields: dict[str, str] = {}
    for name, value in body.items():
        if name == "params":
            if not isinstance(value, dict):
                raise InvalidInput(f"params must be a JSON object, got {type(value).__name__}")
            fields[name] = json.dumps(value)
        elif isinstance(value, list) and name == "intrinsics":
            fields[name] = ",".join(str(v) for v in value)
        elif isinstance(value, bool | dict | list) or value is None:
            raise InvalidInput(f"{name} must be a number or a string, got {json.dumps(value)}")
        else:
            fields[str(name)] = str(value)
    request = parse_upload_form(fields)
    read = request["read"]
    if "gravity" in request:  # inside a params object
        raise InvalidInput("a map takes no gravity: each frame's pose (camera to world) "
                           "says where the camera was, and the map finds up from them")
    if "intrinsics" not in read and "camera" not in read:
        raise InvalidInput("a map needs its camera: 'intrinsics' as fx,fy,cx,cy in pixels, "
                           "or a 'camera' preset (GET /v1/cameras); got neither")
    return request


def map_intrinsics(request: dict[str, Any]) -> Intrinsics:
    """The intrinsics a map is opened with: the request's own, else its camera preset's."""
    read = request["read"]
    if "intrinsics" in read:
        return Intrinsics.parse(read["intrinsics"])
    return get_camera_preset(read["camera"]).intrinsics


_POSE_SEPARATORS = re.compile(r"[\s,;]+")


def parse_pose(text: str | None, frame: str) -> Any:
    """The ``pose`` field: 16 numbers, row-major (camera to world, metres), checked.

    Whitespace- or comma-separated, or a JSON array (flat, or 4 rows of 4).
    Raises InvalidInput naming ``frame``.
    """
    if text is None or not text.strip():
        raise InvalidInput(f"pose of {frame}: missing; expected the field 'pose' with 16 "
                           "numbers, row-major (the 4x4 camera-to-world transform, metres)")
    stripped = text.strip()
    values: Any
    if stripped.startswith("["):
        try:
            values = json.loads(stripped)
        except (json.JSONDecodeError, RecursionError):
            raise InvalidInput(f"pose of {frame}: expected 16 numbers, got {stripped!r:.80}"
                               ) from None
        if isinstance(values, list) and all(isinstance(row, list) for row in values):
            values = [v for row in values for v in row]
        if not isinstance(values, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            raise InvalidInput(f"pose of {frame}: expected 16 numbers, got {stripped!r:.80}")
    else:
        try:
            values = [float(part) for part in _POSE_SEPARATORS.split(stripped) if part]
        except ValueError:
            raise InvalidInput(f"pose of {frame}: expected 16 numbers, got {stripped!r:.80}"
                               ) from None
    return check_pose(values, frame)


def summarise(scene: Scene) -> dict[str, Any]:
    """What a map's answers say of its scene: counts, element ids, heights, warnings."""
    walls = [w.id for w in scene.walls] + [w.id for w in scene.oblique_walls]
    objects = [o.id for o in scene.objects]
    return {
        "walls": len(walls), "objects": len(objects), "wall_ids": walls,
        "object_ids": objects, "floor_height": round(float(scene.floor.height), 4),
        "ceiling_height": (round(float(scene.ceiling.height), 4)
                           if scene.ceiling is not None else None),
        "warnings": [str(w) for w in scene.warnings],
    }


def _write_atomically(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _flock(fd: int, mode: int, timeout: float) -> bool:
    """``flock(fd, mode)`` within ``timeout`` s (polled, non-blocking); whether it was got."""
    deadline = time.monotonic() + timeout
    delay = 0.0005
    while True:
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(delay)
            delay = min(2 * delay, 0.01)


def _load_map_state(data: bytes) -> MapState:
    from manhattan_mesh.core.fusion import MapState

    return MapState.from_bytes(data)


def _new_map_state(intrinsics: Intrinsics, request: dict[str, Any]) -> MapState:
    from manhattan_mesh.core.fusion import MapState
    from manhattan_mesh.core.params import Parameters

    return MapState.create(intrinsics, Parameters.from_mapping(request.get("params", {})))


@dataclass(frozen=True, slots=True)
class _Held:
    """A map's lock, held: this process's thread lock and the flock's descriptor."""

    thread_lock: threading.Lock
    fd: int


@dataclass(frozen=True, slots=True)
class MapPage:
    """A page of a caller's maps; ``next_cursor`` is None on the last."""

    records: list[MapRecord]
    total: int
    next_cursor: int | None


@dataclass(frozen=True, slots=True)
class MapExport:
    """An export of a map, in memory (its view may be pruned once it is released)."""

    content: bytes
    etag: str  # quoted, strong: a hash of the content
    media_type: str
    download_name: str
    cache: str  # "hit" or "miss"


@dataclass(frozen=True, slots=True)
class Appended:
    """An append's outcome: the map after it, and where the time went (ms)."""

    record: MapRecord
    changed: bool
    warning: str | None  # why the scene stayed as it was (no room in the frames yet, ...)
    timings_ms: dict[str, float]


class Maps:
    """Open, append to, read, list, export and delete maps; remove idle ones."""

    def __init__(self, settings: Settings, store: SqlJobStore, executor: Executor) -> None:
        self.settings = settings
        self.store = store
        self.executor = executor
        self.maps_dir = store.maps_dir
        #: Map id -> its state, most recently used last (this process's cache).
        self._states: OrderedDict[str, MapState] = OrderedDict()
        self._states_lock = threading.Lock()
        #: Threads of this process queue on these before the flock (which they would poll).
        self._locks: defaultdict[str, threading.Lock] = defaultdict(threading.Lock)
        self._export_locks: defaultdict[str, threading.Lock] = defaultdict(threading.Lock)
        self._guard = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: Writes the states appends leave (after their answers), in order.
        self._writer = concurrent.futures.ThreadPoolExecutor(
            max_workers=2, thread_name_prefix="map-writer")

    # --- files and locks ---------------------------------------------------------------

    def map_dir(self, map_id: str) -> Path:
        return self.maps_dir / map_id

    def scene_path(self, map_id: str) -> Path:
        return self.map_dir(map_id) / worker.SCENE_FILE

    def _acquire(self, map_id: str) -> _Held:
        """This map, exclusively: threads here, and every process on the data folder.

        Released by :meth:`_release`, in this thread or another (the writer's).
        """
        timeout = self.settings.map_lock_timeout
        started = time.monotonic()
        with self._guard:
            thread_lock = self._locks[map_id]
        if not thread_lock.acquire(timeout=timeout):
            raise MapBusy(map_id, timeout)
        try:
            fd = os.open(self.map_dir(map_id) / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        except FileNotFoundError:  # its folder is gone: removed meanwhile
            thread_lock.release()
            raise MapNotFound(map_id) from None
        left = max(0.0, timeout - (time.monotonic() - started))
        if not _flock(fd, fcntl.LOCK_EX, left):
            os.close(fd)
            thread_lock.release()
            raise MapBusy(map_id, timeout)
        return _Held(thread_lock, fd)

    @staticmethod
    def _release(held: _Held) -> None:
        os.close(held.fd)  # releases the flock
        held.thread_lock.release()

    @contextlib.contextmanager
    def _locked(self, map_id: str) -> Iterator[None]:
        held = self._acquire(map_id)
        try:
            yield
        finally:
            self._release(held)

    def _remove_files(self, map_id: str) -> None:
        """The map's folder, once no request of any process works in it."""
        with contextlib.suppress(MapNotFound, MapBusy), self._locked(map_id):
            shutil.rmtree(self.map_dir(map_id), ignore_errors=True)
        shutil.rmtree(self.map_dir(map_id), ignore_errors=True)  # busy: removed regardless
        self._forget(map_id)

    # --- states ------------------------------------------------------------------------

    def _forget(self, map_id: str) -> None:
        with self._states_lock:
            self._states.pop(map_id, None)
        with self._guard:
            self._locks.pop(map_id, None)

    def _state(self, record: MapRecord) -> MapState:
        """The map's state at its recorded frame count (called under its lock)."""
        with self._states_lock:
            state = self._states.get(record.id)
            if state is not None and state.frames == record.frames:
                self._states.move_to_end(record.id)
                return state
        try:
            data = (self.map_dir(record.id) / STATE_FILE).read_bytes()
        except FileNotFoundError:
            raise MapNotFound(record.id) from None
        state = _load_map_state(data)
        self._keep(record.id, state)
        return state

    def _keep(self, map_id: str, state: MapState) -> None:
        with self._states_lock:
            self._states[map_id] = state
            self._states.move_to_end(map_id)
            while len(self._states) > self.settings.map_cache:
                self._states.popitem(last=False)

    # --- open, read, list, delete -------------------------------------------------------

    def create(self, caller: str, request: dict[str, Any]) -> MapRecord:
        """Open a map with ``request`` (:func:`parse_map_request`). Raises MapLimit."""
        state = _new_map_state(map_intrinsics(request), request)
        map_id = self.store.new_id()
        folder = self.map_dir(map_id)
        folder.mkdir(parents=True)
        try:
            (folder / LOCK_FILE).touch()
            _write_atomically(folder / STATE_FILE, state.to_bytes())
            now = time.time()
            record = self.store.create_map(
                MapRecord(id=map_id, owner=caller, created_at=now, updated_at=now,
                          used_at=now, request=request),
                self.settings.max_maps)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        if record is None:
            shutil.rmtree(folder, ignore_errors=True)
            raise MapLimit(self.settings.max_maps)
        self._keep(map_id, state)
        return record

    def get(self, caller: str, map_id: str, touch: bool = True) -> MapRecord:
        """The caller's map; reading it counts as a use (its idle time starts again)."""
        record = self.store.get_map(map_id, caller, touch=time.time() if touch else None)
        if record is None:
            raise MapNotFound(map_id)
        return record

    def scene(self, record: MapRecord) -> dict[str, Any] | None:
        """The map's current scene (``scene.json``), or None before structure is found."""
        if record.revision == 0:
            return None
        try:
            scene: dict[str, Any] = json.loads(self.scene_path(record.id).read_bytes())
        except FileNotFoundError:  # removed meanwhile, or an earlier scene: none now
            return None
        return scene

    def page(self, caller: str, limit: int, cursor: int) -> MapPage:
        records = self.store.list_maps(caller, limit + 1, cursor)
        more = len(records) > limit
        records = records[:limit]
        return MapPage(records, self.store.count_maps(caller),
                       records[-1].seq if more else None)

    def delete(self, caller: str, map_id: str) -> None:
        """The map and its files are gone (an append in progress finishes first)."""
        if not self.store.delete_map(map_id, caller):
            raise MapNotFound(map_id)
        self._remove_files(map_id)

    # --- append ------------------------------------------------------------------------

    def read_frame(self, record: MapRecord, data: bytes, name: str, frame: str) -> Any:
        """The upload as a depth frame, read with the map's options and the upload limits."""
        from manhattan_mesh.core.inputs import DepthFrame

        read = record.request.get("read", {})
        settings = self.settings
        frame_data = read_input(
            data, name=name, input_format=read.get("input_format"),
            intrinsics=read.get("intrinsics"), camera=read.get("camera"),
            depth_scale=read.get("depth_scale"), depth_encoding=read.get("depth_encoding"),
            limits=ReadLimits(settings.max_upload_bytes, settings.max_points,
                              settings.max_pixels),
        )
        if not isinstance(frame_data, DepthFrame):
            raise InvalidInput(f"{frame}: a map takes depth maps (png, pgm, tiff, or an (H, W) "
                               "npy), got a point cloud")
        return frame_data

    def append(self, caller: str, map_id: str, data: bytes, name: str,
               pose_text: str | None) -> Appended:
        """Fuse one posed depth frame into the map; the map after it.

        Raises MapNotFound, MapFrameLimit, MapBusy, or the ReconError of a
        bad frame or pose (4xx, naming the frame).
        """
        started = time.perf_counter()
        record = self.get(caller, map_id, touch=False)
        frame = f"frame {record.frames + 1} ({name})"
        if record.frames >= self.settings.map_max_frames:
            raise MapFrameLimit(map_id, self.settings.map_max_frames)
        pose = parse_pose(pose_text, frame)
        depth = self.read_frame(record, data, name, frame)
        timings = {"decode_ms": 1000 * (time.perf_counter() - started)}
        held = self._acquire(map_id)
        handed = False
        try:
            waited = time.perf_counter()
            locked = self.store.get_map(map_id, caller)  # as it stands now, under the lock
            if locked is None:
                raise MapNotFound(map_id)
            if locked.frames >= self.settings.map_max_frames:
                raise MapFrameLimit(map_id, self.settings.map_max_frames)
            state = self._state(locked)
            try:
                update = state.append(depth, pose, name=frame)
            except BaseException:
                self._forget(map_id)  # half-fused, maybe: read the file again next time
                raise
            fused = time.perf_counter()
            revision, summary = locked.revision, locked.summary
            if update.changed:
                revision += 1
                if update.reconstruction is None:
                    summary = None
                    self.scene_path(map_id).unlink(missing_ok=True)
                else:
                    summary = summarise(update.reconstruction.scene)
                    _write_atomically(self.scene_path(map_id),
                                      scene_to_json(update.reconstruction.scene))
            updated = self.store.update_map(map_id, state.frames, revision, summary,
                                            time.time())
            if updated is None:  # deleted while it was fused: gone
                self._forget(map_id)
                raise MapNotFound(map_id)
            # The state is written after the answer, still under the lock: the next
            # request on this map (of any process) waits for it, and reads it whole.
            self._writer.submit(self._persist, map_id, state, held)
            handed = True
            saved = time.perf_counter()
        finally:
            if not handed:
                self._release(held)
        timings.update(wait_ms=1000 * (waited - started) - timings["decode_ms"],
                       fuse_ms=1000 * (fused - waited), save_ms=1000 * (saved - fused),
                       total_ms=1000 * (saved - started))
        return Appended(updated, bool(update.changed), getattr(update, "warning", None),
                        {k: round(v, 2) for k, v in timings.items()})

    def _persist(self, map_id: str, state: MapState, held: _Held) -> None:
        """Write the state an append left, then let the map go (the writer thread).

        A failure is logged and the state forgotten here: the next append reads
        the file again, a frame behind the answer that was sent.
        """
        try:
            folder = self.map_dir(map_id)
            _write_atomically(folder / STATE_FILE, state.to_bytes())
            self._prune_views(folder, keep=None)
        except Exception:
            logger.exception("could not write the state of map %s", map_id)
            self._forget(map_id)
        finally:
            self._release(held)

    # --- export ------------------------------------------------------------------------

    def export(self, caller: str, map_id: str, format: str, options: ExportOptions
               ) -> MapExport:
        """The map's export in ``format`` now: made once per frame count and option set.

        Raises MapNotFound, UnknownExporter, MapEmpty, MapBusy, Busy or Refused.
        """
        record = self.get(caller, map_id)
        exporter = get_exporter(format)
        if record.revision == 0 or record.summary is None:
            raise MapEmpty(record)
        view, fd = self._view(record)
        try:
            key = json.dumps(dataclasses.asdict(options), sort_keys=True)
            digest = hashlib.sha256(f"{exporter.name}{key}".encode()).hexdigest()[:16]
            download = file_name(exporter, options)
            exports = view / worker.EXPORTS_DIR
            exports.mkdir(exist_ok=True)
            path = exports / f"{exporter.name}-{digest}{Path(download).suffix}"
            tag_file = path.with_name(path.name + ".etag")
            cache = "hit"
            with self._guard:
                lock = self._export_locks[str(path)]
            with lock:
                if not path.exists():
                    cache = "miss"
                    self.executor.export(view, exporter.name, json.loads(key), path,
                                         self.settings.export_time_limit)
                    tag_file.unlink(missing_ok=True)
                if not tag_file.exists():
                    _write_atomically(
                        tag_file, hashlib.sha256(path.read_bytes()).hexdigest()[:32].encode())
            with self._guard:
                self._export_locks.pop(str(path), None)
            # Read while the view is held: it may be pruned once released.
            return MapExport(path.read_bytes(), '"' + tag_file.read_text().strip() + '"',
                             media_type(exporter, options), download, cache)
        finally:
            os.close(fd)

    def _view(self, record: MapRecord) -> tuple[Path, int]:
        """``views/<frames>/`` of the map as it stands, and a shared flock on it (an fd)."""
        with self._locked(record.id):
            fresh = self.store.get_map(record.id, record.owner)
            if fresh is None:
                raise MapNotFound(record.id)
            views = self.map_dir(record.id) / VIEWS_DIR
            target = views / str(fresh.frames)
            if not target.is_dir():
                result = self._state(fresh).reconstruction()
                if result is None:
                    raise MapEmpty(fresh)
                tmp = views / f".{fresh.frames}.{uuid.uuid4().hex}"
                tmp.mkdir(parents=True)
                worker.save_result(tmp, result)
                (tmp / LOCK_FILE).touch()
                os.rename(tmp, target)
            fd = os.open(target / LOCK_FILE, os.O_RDWR)
            # Only exclusive holders are pruners, which never wait: this is at once.
            fcntl.flock(fd, fcntl.LOCK_SH)
            self._prune_views(self.map_dir(record.id), keep=target.name)
        return target, fd

    @staticmethod
    def _prune_views(folder: Path, keep: str | None) -> None:
        """Remove the views but ``keep`` that no export holds (called under the map's lock)."""
        views = folder / VIEWS_DIR
        if not views.is_dir():
            return
        for view in views.iterdir():
            if view.name == keep:
                continue
            if view.name.startswith("."):  # a snapshot a crash left half-written
                shutil.rmtree(view, ignore_errors=True)
                continue
            try:
                fd = os.open(view / LOCK_FILE, os.O_RDWR)
            except FileNotFoundError:
                shutil.rmtree(view, ignore_errors=True)
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:  # being exported from: the next prune takes it
                os.close(fd)
                continue
            shutil.rmtree(view, ignore_errors=True)
            os.close(fd)

    # --- the sweeper -------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="map-sweeper", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the sweeper, and write the states appends left (before the store closes)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        self._writer.shutdown(wait=True)

    def _loop(self) -> None:
        every = min(max(self.settings.map_idle_lifetime / 4, 0.05), SWEEP_MAX_S)
        while not self._stop.wait(every):
            try:
                self.sweep()
            except StoreUnavailable as exc:
                logger.warning("map sweeper waits for the database: %s", exc)
            except Exception:  # the sweeper must outlive any one failure
                logger.exception("map sweep failed")

    def sweep(self, now: float | None = None) -> list[str]:
        """Remove the maps idle for ``map_idle_lifetime``, and folders no map owns; the
        ids of the maps removed."""
        now = time.time() if now is None else now
        expired = self.store.expire_maps(now - self.settings.map_idle_lifetime)
        for map_id in expired:
            logger.info("map %s removed after %g s without use", map_id,
                        self.settings.map_idle_lifetime)
            self._remove_files(map_id)
        if self.maps_dir.is_dir():
            folders = [p for p in self.maps_dir.iterdir() if p.is_dir()]
            old = [p for p in folders if now - p.stat().st_mtime > ORPHAN_AGE_S]
            if old:
                owned = self.store.map_ids(p.name for p in old)
                for folder in old:
                    if folder.name not in owned:
                        self._remove_files(folder.name)
        return expired

    def expires_at(self, record: MapRecord) -> float:
        return record.used_at + self.settings.map_idle_lifetime


def server_timing(timings_ms: dict[str, float]) -> str:
    """An append's timings as a ``Server-Timing`` header (W3C Server Timing)."""
    parts = [f"{name.removesuffix('_ms')};dur={value:g}" for name, value in timings_ms.items()
             if math.isfinite(value)]
    return ", ".join(parts)


__all__ = [
    "Appended",
    "MapBusy",
    "MapEmpty",
    "MapExport",
    "MapFrameLimit",
    "MapLimit",
    "MapNotFound",
    "MapPage",
    "Maps",
    "map_intrinsics",
    "parse_map_request",
    "parse_pose",
    "server_timing",
    "summarise",
]
