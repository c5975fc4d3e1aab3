"""AIRMT: IR camera frame -> LED blobs -> vest cluster -> marker centroid (paper eq 1-3).

Pure logic: no Zenoh, no I/O. The frames come from the bus: the referee's in simulation,
the ircam source's on the robot. The image size is each frame's own (a camera's real
resolution): the midpoint origin (eq 1) and the marker's width/height follow it.

Pixel coordinates are continuous (INTERFACES.md): the centre of column i is u = i + 0.5,
so the centre OpenCV reports for a blob (in pixel indices) is shifted by +0.5.

Strays. The frame can hold bright spots that are not vest LEDs: sun patches (big, or not
round, or dimmer than an LED's saturated core) and reflections (single spots away from the
vest). The first kind is refused blob by blob (`blob_filter`); the second by keeping only
the vest's cluster: blobs linked by single linkage within a radius that scales with the
blob size, since both the LED spacing and the blob size shrink with distance
(`largest_cluster`), then refusing cluster members whose size is off the others'
(`size_outliers`: a far-away wall spot beside a near vest), that stand off the LED grid
(`neighbour_outliers`: every LED has a partner one spacing away) or that lie far from the
cluster's median (`reject_outliers`). A cluster of fewer than `min_blobs` (default 2) is
not the vest: on the referee's frames a lone spot is far more often a stray than the one
LED left in view. Every refused blob counts in `rejected`.

Speed: `find_components` labels only the cells of a coarse grid that hold bright pixels,
and `Logic` searches an ROI around the last cluster first.
"""

from __future__ import annotations

from collections import Counter

import cv2
import numpy as np

from services.common.params import ParamLogic
from services.common.smallstats import column_medians, median
from services.common.viewspace import midpoint_origin, to_midpoint_frame


def marker_centroid(points) -> np.ndarray | None:
    """Eq 3: m = (1/n) sum p'_i over the n >= 1 vest blobs; None when n = 0."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(points) == 0:
        return None
    return points.mean(axis=0)


def label_type(binary: np.ndarray) -> int:
    """16-bit labels when the image cannot hold more components than they count (8-connected:
    one per 2 x 2 cell at most), else 32-bit. OpenCV's 32-bit path took 139 us on a 129 x 129
    ROI here, the 16-bit one 42 us, with the same labels, stats and centres."""
    height, width = binary.shape
    return cv2.CV_16U if ((height + 1) // 2) * ((width + 1) // 2) < 65535 else cv2.CV_32S


def label_components(binary: np.ndarray, x0: int = 0, y0: int = 0):
    """Components of a binary image: (stats [x, y, w, h, area], centres continuous), offset."""
    _, _, stats, centres = cv2.connectedComponentsWithStats(
        binary, connectivity=8, ltype=label_type(binary)
    )
    stats, centres = stats[1:].copy(), centres[1:] + 0.5
    stats[:, 0] += x0
    stats[:, 1] += y0
    return stats, centres + [x0, y0]


def coarse_boxes(binary: np.ndarray, step: int) -> np.ndarray:
    """Boxes (x, y, w, h) of the step x step cells holding bright pixels, grouped (8-connected).

    Every full-resolution component lies inside exactly one box, so labelling each box
    alone finds the same components as labelling the whole image, much faster on a dark frame.
    """
    height, width = binary.shape
    small = cv2.resize(binary, (width // step, height // step), interpolation=cv2.INTER_AREA)
    small = (small > 0).view(np.uint8)
    _, _, stats, _ = cv2.connectedComponentsWithStats(
        small, connectivity=8, ltype=label_type(small)
    )
    return stats[1:, :4] * step


def find_components(image: np.ndarray, threshold: int, step: int = 0):
    """Connected bright regions: (stats (k, 5) [x, y, w, h, area], centres (k, 2) continuous).

    `step` > 1 labels only the cells of a coarse grid that hold bright pixels (the image's
    sides must be multiples of step; otherwise the whole image is labelled).
    """
    _, binary = cv2.threshold(image, threshold, 255, cv2.THRESH_BINARY)
    height, width = binary.shape
    if step <= 1 or height % step or width % step:
        return label_components(binary)
    parts = [
        label_components(binary[y : y + h, x : x + w], x, y)
        for x, y, w, h in coarse_boxes(binary, step)
    ]
    if not parts:
        return np.zeros((0, 5), dtype=np.int32), np.zeros((0, 2))
    stats, centres = zip(*parts, strict=True)
    return np.concatenate(stats), np.concatenate(centres)


# A frame holds a handful of blobs: the per-blob work below runs on Python lists, because
# each numpy call on a few values costs more in argument handling than the work itself.


def bbox_peaks(image: np.ndarray, stats: np.ndarray) -> np.ndarray:
    """Brightest grey level inside each component's bounding box."""
    boxes = np.asarray(stats).reshape(-1, 5).tolist()
    return np.array([int(image[y : y + h, x : x + w].max()) for x, y, w, h, _ in boxes], dtype=int)


def blob_filter(stats, peaks, min_area, max_area, min_fill, max_aspect, min_peak) -> np.ndarray:
    """Mask of components that look like one LED: size, roundness and a saturated core."""
    rows = np.asarray(stats).reshape(-1, 5).tolist()
    return np.array(
        [
            area <= max_area
            and area / max(w * h, 1) >= min_fill
            and max(w, h) / max(min(w, h), 1) <= max_aspect
            and peak >= min_peak
            for (_, _, w, h, area), peak in zip(
                rows, np.asarray(peaks).reshape(-1).tolist(), strict=True
            )
        ],
        dtype=bool,
    )


def blob_radius(area) -> np.ndarray:
    """Equivalent radius (px) of a blob of `area` px: r = sqrt(area / pi)."""
    return np.sqrt(np.asarray(area, dtype=float) / np.pi)


def cluster_radius(radii, k: float, min_px: float) -> float:
    """Linking radius (px): k times the median blob radius, never below min_px."""
    radii = np.asarray(radii, dtype=float)
    if radii.size == 0:
        return float(min_px)
    return float(max(min_px, k * median(radii)))


def pair_distances(centres: np.ndarray) -> np.ndarray:
    """(n, n) distances between points (n, 2): np.linalg.norm's own arithmetic, without
    its argument handling."""
    gaps = centres[:, None] - centres[None]
    return np.sqrt(np.add.reduce(gaps * gaps, axis=2))


def link_groups(centres, radius: float) -> np.ndarray:
    """Single-linkage group label per point: points closer than `radius` share a label, the
    smallest index in their group."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    adjacent = (pair_distances(centres) <= radius).tolist()
    labels = [-1] * len(centres)
    for first in range(len(centres)):
        if labels[first] >= 0:
            continue
        labels[first], todo = first, [first]
        while todo:
            row = adjacent[todo.pop()]
            for j, linked in enumerate(row):
                if linked and labels[j] < 0:
                    labels[j] = first
                    todo.append(j)
    return np.array(labels, dtype=int)


def largest_cluster(centres, radius: float, prefer=None) -> np.ndarray:
    """Indices of the biggest group; a tie goes to the group nearest `prefer` (raw px)."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) == 0:
        return np.zeros(0, dtype=int)
    labels = link_groups(centres, radius)
    sizes = Counter(labels.tolist())
    biggest = max(sizes.values())
    candidates = sorted(g for g, size in sizes.items() if size == biggest)
    if prefer is not None and len(candidates) > 1:
        gaps = [np.linalg.norm(centres[labels == g].mean(axis=0) - prefer) for g in candidates]
        candidates = [candidates[int(np.argmin(gaps))]]
    return np.flatnonzero(labels == candidates[0])


def reject_outliers(centres, k: float, min_px: float) -> np.ndarray:
    """Mask of points within max(min_px, k * median distance) of the median centre."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) == 0:
        return np.zeros(0, dtype=bool)
    gaps = np.linalg.norm(centres - column_medians(centres), axis=1)
    return gaps <= max(min_px, k * median(gaps))


def neighbour_outliers(centres, k: float) -> np.ndarray:
    """Mask of points kept: nearest-neighbour gap <= k times the median such gap (n >= 3).

    Every vest LED has a partner one LED spacing away; a stray that joined the cluster
    stands off the grid.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) < 3 or k <= 0:
        return np.ones(len(centres), dtype=bool)
    gaps = pair_distances(centres)
    np.fill_diagonal(gaps, np.inf)
    nearest = gaps.min(axis=1)
    return nearest <= k * median(nearest)


def size_outliers(areas, k: float, min_median: float) -> np.ndarray:
    """Mask of blobs kept: area within a factor k of the median area (LEDs share a distance).

    Tiny blobs (median area < min_median px) are too quantised to compare: all kept.
    """
    areas = np.asarray(areas, dtype=float)
    if len(areas) < 3 or k <= 0 or median(areas) < min_median:
        return np.ones(len(areas), dtype=bool)
    ratio = areas / median(areas)
    return (ratio <= k) & (ratio >= 1.0 / k)


def select_vest(image: np.ndarray, p: dict, prefer=None) -> tuple[np.ndarray, np.ndarray, int]:
    """(centres (k, 2) raw px, radii (k,), rejected) of the vest's blobs in `image`."""
    stats, centres = find_components(image, p["threshold"], p["coarse_step"])
    real = stats[:, 4] >= p["min_area"]  # specks of sensor noise are not blobs at all
    stats, centres = stats[real], centres[real]
    peaks = bbox_peaks(image, stats)
    ok = blob_filter(
        stats, peaks, p["min_area"], p["max_area"], p["min_fill"], p["max_aspect"], p["min_peak"]
    )
    stats, centres = stats[ok], centres[ok]
    radii = blob_radius(stats[:, 4])
    link = cluster_radius(radii, p["cluster_k"], p["cluster_min_px"])
    keep = largest_cluster(centres, link, prefer)
    keep = keep[size_outliers(stats[keep, 4], p["size_k"], p["size_min_area"])]
    keep = keep[neighbour_outliers(centres[keep], p["neighbour_k"])]
    keep = keep[reject_outliers(centres[keep], p["outlier_k"], p["outlier_min_px"])]
    if len(keep) < p["min_blobs"]:
        keep = keep[:0]
    rejected = int(np.count_nonzero(real)) - len(keep)
    return centres[keep], radii[keep], rejected


def roi_box(centre, half, width: int, height: int) -> tuple[int, int, int, int]:
    """Window (x0, y0, x1, y1), half-size `half` (x, y px) around `centre`, clipped."""
    x0 = int(max(0, np.floor(centre[0] - half[0])))
    y0 = int(max(0, np.floor(centre[1] - half[1])))
    x1 = int(min(width, np.ceil(centre[0] + half[0])))
    y1 = int(min(height, np.ceil(centre[1] + half[1])))
    return x0, y0, x1, y1


def roi_half_size(centres, radii, margin: float, min_half: float) -> np.ndarray:
    """Half-size (x, y) of the next ROI: the cluster's extent plus blob size plus a margin."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    extent = np.abs(centres - centres.mean(axis=0)).max(axis=0) + float(np.max(radii))
    return np.maximum(extent + margin, min_half)


def marker_body(centres, rejected: int, width: int, height: int) -> dict:
    """The `airmt/marker` body for the vest blob centres found (raw px)."""
    points = to_midpoint_frame(centres, midpoint_origin(width, height))
    centroid = marker_centroid(points)
    return {
        "visible": centroid is not None,
        "blobs": np.asarray(centres, dtype=float).reshape(-1, 2).tolist(),
        "points": points.tolist(),
        "centroid": None if centroid is None else centroid.tolist(),
        "count": len(points),
        "rejected": int(rejected),
        "width": int(width),
        "height": int(height),
    }


class Logic(ParamLogic):
    """`airmt/frame` -> `airmt/marker`, tracking an ROI around the last cluster."""

    name = "airmt"

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)
        cv2.setNumThreads(int(self.p["cv_threads"]))
        self._last = None  # (centre raw px, half-size) of the last cluster, for the ROI

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, int]:
        """Vest blob centres (raw px) and rejected count: ROI first, full frame as fall back."""
        height, width = image.shape
        if self.p["roi"] and self._last is not None:
            x0, y0, x1, y1 = roi_box(*self._last, width, height)
            centres, radii, rejected = select_vest(image[y0:y1, x0:x1], self.p)
            if len(centres):
                return self._remember(centres + [x0, y0], radii), rejected
        prefer = None if self._last is None else self._last[0]
        centres, radii, rejected = select_vest(image, self.p, prefer)
        return self._remember(centres, radii), rejected

    def _remember(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        if len(centres) == 0:
            self._last = None
        else:
            half = roi_half_size(centres, radii, self.p["roi_margin_px"], self.p["roi_min_half_px"])
            self._last = (centres.mean(axis=0), half)
        return centres

    def snapshot(self):
        """What a step may change, to put back when it raised (see ServiceShell)."""
        return self._last

    def restore(self, saved) -> None:
        self._last = saved

    def step(self, inputs: dict, t: float) -> dict:
        frame = inputs.get("airmt/frame")
        if frame is None:
            return {}
        image = np.asarray(frame["image"], dtype=np.uint8)
        centres, rejected = self.detect(image)
        return {"airmt/marker": marker_body(centres, rejected, image.shape[1], image.shape[0])}
