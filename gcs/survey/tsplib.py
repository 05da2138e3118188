"""Read TSPLIB95 instances (``NODE_COORD_SECTION``, EUC_2D / ATT / CEIL_2D) and bare tour files.

Distances follow TSPLIB: EUC_2D ``d = int(sqrt(dx^2 + dy^2) + 0.5)``; ATT
``r = sqrt((dx^2 + dy^2) / 10)``, ``t = nint(r)``, ``d = t + 1 if t < r else t``;
CEIL_2D ``d = ceil(sqrt(...))``.

Examples
--------
>>> inst = parse_tsplib("NAME : t\\nDIMENSION : 3\\nEDGE_WEIGHT_TYPE : EUC_2D\\n"
...                     "NODE_COORD_SECTION\\n1 0 0\\n2 3 4\\n3 0 1.4\\nEOF\\n")
>>> inst.name, inst.xy.shape, float(inst.distances()[0, 1]), float(inst.distances()[0, 2])
('t', (3, 2), 5.0, 1.0)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

__all__ = ["TsplibInstance", "parse_tour", "parse_tsplib"]


@dataclasses.dataclass(frozen=True)
class TsplibInstance:
    """A TSPLIB instance with 2-D coordinates."""

    name: str
    edge_weight_type: str
    xy: npt.NDArray[np.float64]

    def distances(self) -> npt.NDArray[np.float64]:
        """Integer TSPLIB distances as a float matrix."""
        d = self.xy[:, None, :] - self.xy[None, :, :]
        sq = np.einsum("ijk,ijk->ij", d, d)
        if self.edge_weight_type == "EUC_2D":
            return np.floor(np.sqrt(sq) + 0.5)
        if self.edge_weight_type == "CEIL_2D":
            return np.ceil(np.sqrt(sq))
        if self.edge_weight_type == "ATT":
            r = np.sqrt(sq / 10.0)
            t = np.floor(r + 0.5)
            return np.where(t < r, t + 1, t)
        raise ValueError(f"unsupported EDGE_WEIGHT_TYPE {self.edge_weight_type!r}")


def parse_tsplib(text: str, *, source: str = "<text>") -> TsplibInstance:
    """Parse a TSPLIB ``.tsp`` file's text.

    Raises
    ------
    ValueError
        Naming ``source`` and the line of a malformed coordinate or missing header.
    """
    header: dict[str, str] = {}
    coords: list[tuple[float, float]] = []
    in_coords = False
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line == "EOF":
            if line == "EOF":
                break
            continue
        if in_coords:
            parts = line.split()
            if len(parts) < 3 or not parts[0].lstrip("-").isdigit():
                if ":" in line or line.endswith("SECTION"):
                    in_coords = False
                    continue
                raise ValueError(f"{source}:{lineno}: bad coordinate line {line!r}")
            coords.append((float(parts[1]), float(parts[2])))
        elif line.startswith("NODE_COORD_SECTION"):
            in_coords = True
        elif ":" in line:
            key, _, value = line.partition(":")
            header[key.strip().upper()] = value.strip()
    ewt = header.get("EDGE_WEIGHT_TYPE", "")
    if not coords:
        raise ValueError(f"{source}: no NODE_COORD_SECTION coordinates")
    dim = int(header.get("DIMENSION", len(coords)))
    if dim != len(coords):
        raise ValueError(f"{source}: DIMENSION {dim} but {len(coords)} coordinates")
    return TsplibInstance(header.get("NAME", source), ewt, np.asarray(coords, dtype=float))


def parse_tour(text: str) -> npt.NDArray[np.int64]:
    """Parse a tour file (TSPLIB ``TOUR_SECTION`` or a bare list of 1-based ids) to 0-based ids."""
    ids: list[int] = []
    for raw in text.split():
        if raw.lstrip("-").isdigit():
            v = int(raw)
            if v == -1:
                break
            ids.append(v - 1)
    return np.asarray(ids, dtype=np.int64)
