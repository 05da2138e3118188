"""Frames in and out of the journal: a placed frame as JSON + a links blob, and back into a pipeline.

A frame's *placement* is what the pipeline computed for it: the merged geotag (EXIF plus the
CAMERA_FEEDBACK it was matched with, which a resumed run no longer has), the scale applied to
its pixels, the raster size, its :class:`~gcs.imagery.framestore.FrameResult` (kept up to date
after global adjustments move it) and ``road_H``, the ``H_img_to_global`` the road mapper fused
its road evidence with (never changed afterwards, so a restored road map is the same map).
Feature links (index pairs into the frame's features, which are detected again deterministically)
go in a compact ``numpy.savez`` blob.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import pathlib
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["links_blob", "links_from_blob", "placement_doc", "restore_frames", "restore_unplaced", "result_doc",
           "result_from_doc", "tag_from_doc"]

logger = logging.getLogger(__name__)


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def result_doc(result: Any) -> dict[str, Any]:
    """A :class:`FrameResult` as a JSON-able dict (every field)."""
    return {f.name: _plain(getattr(result, f.name)) for f in dataclasses.fields(result)}


def result_from_doc(doc: dict[str, Any]) -> Any:
    """The inverse of :func:`result_doc`."""
    from gcs.imagery.framestore import FrameResult

    d = dict(doc)
    for k in ("H_img_to_global", "H_nadir"):
        d[k] = np.asarray(d[k], float)
    for k in ("centre_global_px", "predicted_centre_px", "neighbours", "tilt_deg"):
        if d.get(k) is not None:
            d[k] = tuple(d[k])
    names = {f.name for f in dataclasses.fields(FrameResult)}
    return FrameResult(**{k: v for k, v in d.items() if k in names})


def tag_from_doc(doc: dict[str, Any]) -> Any:
    """A :class:`GeoTag` from its JSON dict."""
    from gcs.imagery.exif import GeoTag

    names = {f.name for f in dataclasses.fields(GeoTag)}
    return GeoTag(**{k: tuple(v) if isinstance(v, list) else v for k, v in doc.items() if k in names})


def placement_doc(placed: Any) -> dict[str, Any]:
    """The journal's placement of a just-placed :class:`~gcs.imagery.pipeline.Placed` frame."""
    tag = {f.name: _plain(getattr(placed.tag, f.name)) for f in dataclasses.fields(placed.tag)}
    return {"tag": tag, "scale": float(placed.scale), "size": list(placed.size_px), "result": result_doc(placed.result),
            "road_H": _plain(placed.result.H_img_to_global)}


def links_blob(links: Sequence[Any], params: Any = None) -> bytes:
    """Feature links (and the adjustment parameters) of a placed frame as one ``.npz`` blob."""
    arrays: dict[str, np.ndarray] = {"other": np.array([lk.other for lk in links], np.int64)}
    for i, lk in enumerate(links):
        arrays[f"q{i}"] = np.asarray(lk.q_idx, np.int32)
        arrays[f"t{i}"] = np.asarray(lk.t_idx, np.int32)
    if params is not None:
        arrays["params"] = np.asarray(params, float)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def links_from_blob(blob: bytes | None) -> tuple[list[Any], np.ndarray | None]:
    """The inverse of :func:`links_blob`: ``(links, params)``."""
    from gcs.imagery.framestore import Link

    if not blob:
        return [], None
    with np.load(io.BytesIO(blob)) as z:
        links = [Link(int(o), z[f"q{i}"].astype(np.intp), z[f"t{i}"].astype(np.intp)) for i, o in enumerate(z["other"])]
        params = z["params"] if "params" in z.files else None
    return links, params


def restore_frames(pipe: Any, rows: Iterable[Any], read: Callable[[str], bytes]) -> tuple[list[str], list[str]]:
    """Re-place the journal's placed frames into ``pipe`` (a MosaicPipeline) in their order.

    Parameters
    ----------
    pipe : MosaicPipeline
    rows : iterable of :class:`gcs.journal.FrameRow`
    read : callable
        ``read(name) -> bytes`` of the image file.

    Returns
    -------
    (restored, lost) : lists of str
        Names put back, and ``"name: why"`` of placed frames whose file can no longer be read.
    """
    restored, lost = [], []
    index: dict[int, int] = {}  # frame index in the earlier run -> index now (a lost file shifts the rest)
    old = -1
    for row in rows:
        if row.placement is None:
            continue
        old += 1
        try:
            data = read(row.name)
            pl = row.placement
            links, params = links_from_blob(row.links)
            links = [dataclasses.replace(lk, other=index[lk.other]) for lk in links if lk.other in index]
            pipe.restore(row.name, data, tag_from_doc(pl["tag"]), result_from_doc(pl["result"]),
                         road_H=np.asarray(pl["road_H"], float), links=links, params=params)
        except Exception as exc:  # noqa: BLE001 - one unreadable file must not stop the resume
            logger.warning("resume: %s not restored: %s", row.name, exc)
            lost.append(f"{row.name}: {type(exc).__name__}: {exc}")
            continue
        index[old] = len(restored)
        restored.append(row.name)
    restore_unplaced(pipe, rows, lost)
    return restored, lost


_COVERAGE = re.compile(r"footprint (\d+(?:\.\d+)?)% covered")


def restore_unplaced(pipe: Any, rows: Iterable[Any], lost: Sequence[str] = ()) -> None:
    """Put the journal's rejected and skipped files back into ``pipe.rejected`` / ``pipe.skipped``
    (so ``frames.json`` still lists them), and each ``lost`` frame as rejected (field ``resume``).

    A rejected row's reason is ``"field: why"`` (as the daemon journals it); a skipped row's is
    ``Skipped.result.error`` (``"footprint 97% covered ..."``), whose coverage is read back (the
    pipeline's ``redundant_coverage`` if it cannot be).
    """
    from gcs.imagery.pipeline import Rejected, Skipped

    for row in rows:
        if row.placement is not None:
            continue
        if row.status == "rejected":
            field, _, why = (row.reason or "").partition(": ")
            pipe.rejected.append(Rejected(row.name, field if why else "", why or field))
        elif row.status == "skipped_redundant":
            m = _COVERAGE.search(row.reason or "")
            pipe.skipped.append(Skipped(row.name, float(m.group(1)) / 100 if m else pipe.params.redundant_coverage))
    for what in lost:
        name, _, why = what.partition(": ")
        pipe.rejected.append(Rejected(name, "resume", f"placed by the earlier run, not restored: {why}"))


def image_path(folders: pathlib.Path | Mapping[str, pathlib.Path], name: str) -> pathlib.Path:
    """The file of frame ``name``: in ``folders`` (one folder, or a folder per name prefix such as
    ``"copter2/"``, ``""`` for names without one; see :class:`gcs.imagery.ingest.FolderWatcher`)."""
    if not isinstance(folders, Mapping):
        return folders / pathlib.PurePath(name).name
    prefix, _, file = name.rpartition("/")
    folder = folders.get(f"{prefix}/" if prefix else "")
    if folder is None:
        raise FileNotFoundError(f"frame {name!r}: no images folder for {prefix or 'the first copter'!r}")
    return folder / file


def read_from(folders: pathlib.Path | Mapping[str, pathlib.Path]) -> Callable[[str], bytes]:
    """``read(name)`` for image files of ``folders`` (see :func:`image_path`)."""
    return lambda name: image_path(folders, name).read_bytes()


class FrameRestore:
    """Journal records of the frames a pipeline placed, and their restore on resume.

    Parameters
    ----------
    pipeline : callable
        ``pipeline()`` -> the :class:`gcs.imagery.pipeline.MosaicPipeline` (made on first use).
    lock : context manager
        Held while frames are read or put back (frame placement runs in another worker thread).
    """

    def __init__(self, pipeline: Callable[[], Any], lock: Any):
        self._pipeline = pipeline
        self._lock = lock
        #: Names an earlier run processed (the folder watcher skips them).
        self.done_names: frozenset[str] = frozenset()

    def frame_record(self, outcome: Any) -> dict[str, Any] | None:
        """``{"placement", "links"}`` of a just-placed frame (None for rejected/skipped ones)."""
        if not hasattr(outcome, "tag"):
            return None
        with self._lock:
            frames = self._pipeline().mosaicker.frames
            f = next((f for f in reversed(frames) if f.name == outcome.file), None)
            links = links_blob(f.links, f.params) if f is not None else None
        return {"placement": placement_doc(outcome), "links": links}

    def placements(self) -> list[tuple[str, str, dict[str, Any], bytes | None]]:
        """Every placed frame's current ``(name, status, result doc, links blob)`` (after adjustments)."""
        with self._lock:
            pipe = self._pipeline()
            return [(p.file, p.result.status, result_doc(p.result), links_blob(f.links, f.params))
                    for p, f in zip(pipe.placed, pipe.mosaicker.frames)]

    def restore_frames(self, rows: Sequence[Any],
                       folder: pathlib.Path | Mapping[str, pathlib.Path]) -> tuple[list[str], list[str]]:
        """Put the journal's frames back (see :func:`restore_frames`); every recorded name is done."""
        with self._lock:
            out = restore_frames(self._pipeline(), rows, read_from(folder))
        self.done_names = frozenset(r.name for r in rows)
        return out
