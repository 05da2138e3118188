"""The learned road segmenter: a small encoder-decoder CNN, run with onnxruntime on the CPU.

The network (``roadnet_v1.onnx`` beside this module, trained by ``tools/train_roadnet.py``)
takes a BGR image as float ``(1, 3, H, W)`` in 0..255 (H, W multiples of 32; it normalises
itself) and returns the road logit per pixel at the same size. It was trained with the image
resampled to a working ground sample distance (``work_gsd_m`` in the model's metadata) and
with scale augmentation around it, so :meth:`RoadNet.probability` resamples a frame of known
GSD to that working GSD (a 640x480 frame at 0.1 m/px runs at 160x120) and runs an image of
unknown GSD as it is, its longer side capped at ``max_side_px``.

The model file carries its metadata (``custom_metadata_map``): ``work_gsd_m``, ``threshold``
(the probability cut chosen on training tiles), ``version`` and ``trained_on``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import pathlib

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["DEFAULT_ROADNET_PATH", "RoadNet", "RoadNetOutput", "load_roadnet"]

#: The packaged network.
DEFAULT_ROADNET_PATH = pathlib.Path(__file__).with_name("roadnet_v1.onnx")

#: Input sides must be multiples of this (five stride-2 stages).
STRIDE = 32


@dataclasses.dataclass(frozen=True)
class RoadNetOutput:
    """Road probability at the working scale ``scale`` (working px = image px * scale)."""

    prob: npt.NDArray[np.float32]
    scale: float


def _pad_to(img: npt.NDArray[np.uint8], m: int) -> tuple[npt.NDArray[np.uint8], int, int]:
    h, w = img.shape[:2]
    ph, pw = (-h) % m, (-w) % m
    if ph or pw:
        img = cv2.copyMakeBorder(img, 0, ph, 0, pw, cv2.BORDER_REFLECT_101)
    return img, h, w


class RoadNet:
    """An onnxruntime session over the road network, with its metadata.

    Parameters
    ----------
    path : path-like, optional
        The ``.onnx`` file (default: the packaged ``roadnet_v1.onnx``).
    threads : int, optional
        Intra-op threads (default: ``GCS_ROADNET_THREADS`` or 2).
    max_side_px : int
        An image of unknown GSD is shrunk until its longer side is at most this.

    Raises
    ------
    ValueError
        The file is missing, not an ONNX model, or lacks the metadata.
    """

    def __init__(self, path: str | pathlib.Path | None = None, *, threads: int | None = None,
                 max_side_px: int = 1536) -> None:
        import onnxruntime as ort

        self.path = pathlib.Path(path) if path is not None else DEFAULT_ROADNET_PATH
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or os.environ.get("GCS_ROADNET_THREADS", 2))
        opts.inter_op_num_threads = 1
        try:
            self._session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
            meta = self._session.get_modelmeta().custom_metadata_map
            self.work_gsd_m = float(meta["work_gsd_m"])
            self.threshold = float(meta.get("threshold", 0.5))
        except Exception as exc:  # onnxruntime raises its own types; name the file
            raise ValueError(f"road network {self.path}: cannot load ({type(exc).__name__}: {exc})") from exc
        self.version = meta.get("version", "?")
        self.trained_on = meta.get("trained_on", "")
        self.max_side_px = max_side_px
        self._input = self._session.get_inputs()[0].name

    def work_scale(self, shape: tuple[int, ...], gsd_m: float | None) -> float:
        """Working px per image px: to ``work_gsd_m`` if the GSD is known, else 1 (capped by ``max_side_px``)."""
        s = gsd_m / self.work_gsd_m if gsd_m and gsd_m > 0 else 1.0
        return min(s, self.max_side_px / max(shape[:2]))

    def logits(self, image_bgr: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """Road logits of a BGR image at its own size (no resampling)."""
        padded, h, w = _pad_to(np.ascontiguousarray(image_bgr[..., :3]), STRIDE)
        x = np.ascontiguousarray(padded.transpose(2, 0, 1)[None].astype(np.float32))
        out = self._session.run(None, {self._input: x})[0]
        return np.ascontiguousarray(out[0, 0, :h, :w], dtype=np.float32)

    def probability(self, image_bgr: npt.NDArray[np.uint8], gsd_m: float | None = None) -> RoadNetOutput:
        """Road probability at the working scale (see the module)."""
        s = self.work_scale(image_bgr.shape, gsd_m)
        img = image_bgr
        if not math.isclose(s, 1.0, rel_tol=1e-3):
            h, w = image_bgr.shape[:2]
            size = (max(STRIDE, round(w * s)), max(STRIDE, round(h * s)))
            img = cv2.resize(image_bgr, size, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
            s = size[0] / w
        z = self.logits(img)
        return RoadNetOutput((1.0 / (1.0 + np.exp(-np.clip(z, -30.0, 30.0)))).astype(np.float32), float(s))

    def mask(self, image_bgr: npt.NDArray[np.uint8], gsd_m: float | None = None) -> npt.NDArray[np.bool_]:
        """Road mask at the image's own size (probability >= the model's threshold)."""
        out = self.probability(image_bgr, gsd_m)
        h, w = image_bgr.shape[:2]
        prob = out.prob
        if prob.shape != (h, w):
            prob = cv2.resize(prob, (w, h), interpolation=cv2.INTER_LINEAR)
        return prob >= self.threshold


@functools.lru_cache(maxsize=2)
def _cached(path: str) -> RoadNet:
    return RoadNet(path)


def load_roadnet(path: str | pathlib.Path | None = None) -> RoadNet:
    """The road network at ``path`` (default: packaged), loaded once per process."""
    return _cached(str(pathlib.Path(path).resolve() if path is not None else DEFAULT_ROADNET_PATH))
