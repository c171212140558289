"""A dataset folder's format: its manifest, and the consumer API that reads its finished scenes.

Layout of a dataset folder ``DIR`` (see ``docs/formats.md``)::

    DIR/manifest.json             format version, spec, objects, finished scenes (with their file checksums), failed scenes
    DIR/journal.jsonl             scenes finished or failed since manifest.json was last compacted, one JSON line each
    DIR/objects/<key>.h5          each object's sampled grasps (ACRONYM layout), made once before the scenes
    DIR/scenes/NNNNNN/scene.h5    the scene file (scenegen/scene_io.py)
    DIR/scenes/NNNNNN/view_MMM*   its rendered views (scenegen/view_files.py)
    DIR/.tmp/                     scenes being written; each is renamed into scenes/ when complete

Generation is :mod:`scenegen.app.dataset`.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labels import atomic_output
from scenegen.errors import DatasetError
from scenegen.scene_io import load_scene
from scenegen.view_files import read_view

__all__ = ["Dataset", "DatasetScene", "Manifest", "ManifestJournal", "MANIFEST", "JOURNAL", "FORMAT_VERSION", "file_sha256", "scene_verified"]

MANIFEST = "manifest.json"
#: 2: the support and the object count of a scene draw from streams of their own (``scenegen.app.seeds``);
#: version 1 drew them from the placement stream, so its datasets differ from version 2's for one seed.
FORMAT_VERSION = 2


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, hex (what the manifest records for each scene and object file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: ``manifest.json`` is indented below this many scenes, one line at or above it.
INDENT_LIMIT = 10_000
#: The journal beside the manifest: one JSON line per scene finished (its entry, with ``scene``) or failed
#: (``{"scene", "failed"}``) since the last compaction.
JOURNAL = "journal.jsonl"


@dataclass
class Manifest:
    """A dataset's manifest: what it is made of, and which scenes are finished or failed.

    On disk it is ``manifest.json`` (a compacted snapshot) plus ``journal.jsonl`` (one JSON line per scene
    finished or failed since): a run appends a line per scene, so writing, resuming and reading cost O(1) per
    scene however large the dataset, and :meth:`compact` folds the journal into the snapshot when a run ends.
    A reader replays the journal, so a dataset whose run was interrupted reads whole.

    Attributes:
        format_version: the dataset format (:data:`FORMAT_VERSION` for new datasets).
        spec: the :class:`scenegen.app.dataset.DatasetSpec` as JSON.
        objects: object source -> its grasp file entry (``file``, ``scale``, ``sha256``).
        done: scene name (``NNNNNN``) -> its entry (``sha256`` of ``scene.h5``, ``objects``, ``not_placed``,
            ``seconds``, ``max_rss_mb``).
        failed: scene name -> the error that stopped it.
    """

    format_version: int
    spec: dict
    objects: dict = field(default_factory=dict)
    done: dict = field(default_factory=dict)
    failed: dict = field(default_factory=dict)

    @staticmethod
    def load(out: str | os.PathLike[str]) -> Manifest | None:
        """The manifest of dataset folder ``out`` with its journal replayed; None if it has none.

        A last journal line cut short (a run killed while writing it) is ignored: its scene is made again.

        Raises:
            DatasetError: the manifest or the journal is damaged, foreign or of a newer format.
        """
        out = Path(out)
        path = out / MANIFEST
        if not path.exists():
            return None
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError:
            raise DatasetError(f"{path}: unreadable manifest (not UTF-8 text: a damaged or foreign file)") from None
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"{path}: unreadable manifest ({e})") from None
        if not isinstance(d, dict) or not isinstance(d.get("done"), dict):
            raise DatasetError(f"{path}: not a scenegen dataset manifest (no 'done' table)")
        version = d.get("format_version", 0)
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise DatasetError(f"{path}: dataset format version {version} is newer than this reader ({FORMAT_VERSION})")
        m = Manifest(version, d.get("spec"), dict(d.get("objects") or {}), d["done"], dict(d.get("failed") or {}))
        m._replay(out / JOURNAL)
        return m

    def _replay(self, journal: Path) -> None:
        try:
            raw = journal.read_bytes()
        except FileNotFoundError:
            return
        except OSError as e:
            raise DatasetError(f"{journal}: unreadable journal ({e.strerror or e})") from None
        text = raw.decode("utf-8", errors="replace")
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # drop a last line cut short by a killed run
        body = text.rstrip("\n").replace("\n\n", "\n")
        if not body:
            return
        import gc

        gc_was_on = gc.isenabled()
        gc.disable()  # a million fresh dicts, none of them cyclic: the collector would only slow the parse
        try:  # one parse of every line at once
            records = json.loads("[" + body.replace("\n", ",") + "]")
        except json.JSONDecodeError:
            for k, ln in enumerate(body.split("\n")):
                try:
                    json.loads(ln)
                except json.JSONDecodeError:
                    raise DatasetError(f"{journal}: line {k + 1} is not a journal entry (a damaged file)") from None
            raise DatasetError(f"{journal}: not a journal (a damaged or foreign file)") from None
        finally:
            if gc_was_on:
                gc.enable()
        try:
            latest = {r["scene"]: r for r in records}  # a scene's last line is its outcome
        except (TypeError, KeyError):
            raise DatasetError(f"{journal}: an entry without a scene name (a damaged or foreign file)") from None
        done, failed = self.done, self.failed
        if not failed and not any("failed" in r for r in latest.values()):
            done.update(latest)  # the common case: every line a finished scene
            return
        for name, r in latest.items():
            if "failed" in r:
                failed[name] = r["failed"]
                done.pop(name, None)
            else:
                done[name] = r
                failed.pop(name, None)

    def to_json(self) -> dict:
        """The snapshot written to ``manifest.json`` (scenes sorted by name)."""
        return {
            "format_version": self.format_version, "spec": self.spec, "objects": dict(sorted(self.objects.items())),
            "done": dict(sorted(self.done.items())), "failed": dict(sorted(self.failed.items())),
        }

    def compact(self, out: str | os.PathLike[str]) -> None:
        """Write ``manifest.json`` (atomically) with everything, then drop the journal it now holds."""
        out = Path(out)
        # indented for a person to read; past INDENT_LIMIT scenes on one line, because the json module's
        # indenting encoder is pure Python (20 s for a million scenes, against 2 s)
        indent = 1 if len(self.done) + len(self.failed) < INDENT_LIMIT else None
        with atomic_output(out / MANIFEST) as tmp:
            tmp.write_text(json.dumps(self.to_json(), indent=indent, sort_keys=True, separators=None if indent else (",", ":")))
        (out / JOURNAL).unlink(missing_ok=True)


class ManifestJournal:
    """Appends scene outcomes to a dataset's journal (:class:`Manifest`), one JSON line each, flushed per line.

    Use as a context manager; each record also updates the in-memory :class:`Manifest`.
    """

    def __init__(self, out: str | os.PathLike[str], manifest: Manifest) -> None:
        self.path = Path(out) / JOURNAL
        self.manifest = manifest
        self._f = open(self.path, "a", encoding="utf-8")

    def done(self, name: str, entry: dict) -> None:
        """Scene ``name`` is finished, with its entry (the line is the entry itself, which names its scene)."""
        entry = {**entry, "scene": name}
        self.manifest.done[name] = entry
        self.manifest.failed.pop(name, None)
        self._write(entry)

    def failed(self, name: str, error: str) -> None:
        """Scene ``name`` failed with ``error``."""
        self.manifest.failed[name] = error
        self.manifest.done.pop(name, None)
        self._write({"scene": name, "failed": error})

    def _write(self, record: dict) -> None:
        self._f.write(json.dumps(record, sort_keys=True, separators=(",", ":")) + "\n")
        self._f.flush()  # a killed run keeps every line written (the OS has it); not fsync'd per scene

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> ManifestJournal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def scene_verified(out: Path, name: str, entry: dict) -> bool:
    """Whether scene ``name``'s file in dataset folder ``out`` exists with the checksum its manifest entry records."""
    f = out / "scenes" / name / "scene.h5"
    return f.is_file() and file_sha256(f) == entry.get("sha256")


class DatasetScene:
    """One scene of a dataset, loaded lazily.

    Attributes:
        path: its folder.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._scene = None

    @property
    def scene(self):
        """The :class:`scenegen.Scene` (objects, poses, meshes, per-object world-frame grasps with labels)."""
        if self._scene is None:
            self._scene = load_scene(self.path / "scene.h5")
        return self._scene

    @property
    def view_paths(self) -> list[Path]:
        return sorted(self.path.glob("view_*.npz"))

    def __len__(self) -> int:
        """Number of views."""
        return len(self.view_paths)

    def view(self, i: int) -> dict[str, np.ndarray]:
        """View i: ``depth (H,W)``, ``mask (H,W)``, ``K (3,3)``, ``T_world_camera (4,4)``,
        ``points_world (N,3)``, ``point_ids (N,)`` (see docs/formats.md)."""
        return read_view(self.view_paths[i])

    def grasps(self) -> dict[str, dict[str, np.ndarray]]:
        """Per placed object: ``transforms (N,4,4)`` world frame, ``success (N,)``, ``collision_free (N,)``."""
        out = {}
        for o in self.scene.placed:
            if o.grasps is not None:
                out[o.name] = {"transforms": o.grasps.transforms, "success": o.grasps.success, "collision_free": o.grasps.collision_free}
        return out


class Dataset:
    """A generated dataset: ``len``, indexing and iteration over its finished scenes (lazy).

    Example::

        ds = scenegen.Dataset("out/dataset")
        s = ds[0]
        view = s.view(0)
        cloud = view["points_world"]                      # (N, 3) float32, world frame
        ids = scenegen.view_files.instance_ids(s.scene)
        for name, g in s.grasps().items():
            visible = ids[name] in set(view["point_ids"])  # the object is seen in this view
            good = g["transforms"][g["success"]]           # (K, 4, 4) grasps that hold and are free
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        manifest = Manifest.load(self.path)
        if manifest is None:
            raise DatasetError(f"{self.path}: not a dataset (no {MANIFEST})")
        self.manifest = manifest
        self.names = sorted(manifest.done)

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, i: int) -> DatasetScene:
        return DatasetScene(self.path / "scenes" / self.names[i])

    def __iter__(self) -> Iterator[DatasetScene]:
        for i in range(len(self)):
            yield self[i]
