"""airmt's list-based and 16-bit-label fast paths give what the numpy/32-bit ones gave, to
the last bit: the references below are the earlier implementations, kept here."""

import cv2
import numpy as np

from services.airmt.logic import blob_filter, label_components, largest_cluster, link_groups


def reference_link_groups(centres, radius):
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    n = len(centres)
    adjacent = np.linalg.norm(centres[:, None] - centres[None], axis=2) <= radius
    labels = np.arange(n)
    for _ in range(n):
        new = np.where(adjacent, labels[None, :], n).min(axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def reference_largest_cluster(centres, radius, prefer=None):
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(centres) == 0:
        return np.zeros(0, dtype=int)
    labels = reference_link_groups(centres, radius)
    groups = np.unique(labels)
    sizes = np.array([np.count_nonzero(labels == g) for g in groups])
    candidates = groups[sizes == sizes.max()]
    if prefer is not None and len(candidates) > 1:
        gaps = [np.linalg.norm(centres[labels == g].mean(axis=0) - prefer) for g in candidates]
        candidates = candidates[[int(np.argmin(gaps))]]
    return np.flatnonzero(labels == candidates[0])


def reference_blob_filter(stats, peaks, min_area, max_area, min_fill, max_aspect, min_peak):
    stats = np.asarray(stats).reshape(-1, 5)
    w, h, area = stats[:, 2], stats[:, 3], stats[:, 4]
    fill = area / np.maximum(w * h, 1)
    aspect = np.maximum(w, h) / np.maximum(np.minimum(w, h), 1)
    return (
        (area <= max_area)
        & (fill >= min_fill)
        & (aspect <= max_aspect)
        & (np.asarray(peaks).reshape(-1) >= min_peak)
    )


def test_grouping_matches_the_reference_on_random_blob_layouts():
    rng = np.random.default_rng(11)
    for _ in range(3000):
        n = int(rng.integers(0, 18))
        centres = rng.uniform(0, 200, (n, 2))
        if rng.random() < 0.3:
            centres = np.round(centres / 22) * 22  # on a grid, as a vest: equal distances
        radius = float(rng.uniform(5, 60))
        prefer = rng.uniform(0, 200, 2) if rng.random() < 0.5 else None
        assert (
            link_groups(centres, radius).tolist() == reference_link_groups(centres, radius).tolist()
        )
        assert np.array_equal(
            largest_cluster(centres, radius, prefer),
            reference_largest_cluster(centres, radius, prefer),
        )


def test_blob_filter_matches_the_reference_on_random_components():
    rng = np.random.default_rng(12)
    for _ in range(3000):
        n = int(rng.integers(0, 12))
        w, h = rng.integers(0, 30, n), rng.integers(0, 30, n)
        area = np.minimum(w * h, rng.integers(0, 400, n))
        stats = np.stack([rng.integers(0, 600, n), rng.integers(0, 400, n), w, h, area], axis=1)
        stats = stats.astype(np.int32)
        peaks = rng.integers(100, 256, n)
        args = (2, float(rng.uniform(50, 400)), float(rng.uniform(0.2, 0.7)), 3.0, 200)
        assert blob_filter(stats, peaks, *args).tolist() == (
            reference_blob_filter(stats, peaks, *args).tolist()
        )


def test_16_bit_labels_give_the_32_bit_components():
    rng = np.random.default_rng(13)
    for _ in range(1500):
        h, w = int(rng.integers(1, 200)), int(rng.integers(1, 200))
        binary = np.zeros((h, w), np.uint8)
        if rng.random() < 0.3:
            binary[rng.random((h, w)) < rng.uniform(0.01, 0.9)] = 255  # noise: many specks
        for _ in range(int(rng.integers(0, 12))):
            centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.circle(binary, centre, int(rng.integers(1, 9)), 255, -1)
        _, _, stats, centres = cv2.connectedComponentsWithStats(binary, connectivity=8)
        got_stats, got_centres = label_components(binary, 3, 4)
        assert np.array_equal(got_stats[:, 2:], stats[1:, 2:])
        assert np.array_equal(got_stats[:, :2], stats[1:, :2] + [3, 4])
        assert np.array_equal(got_centres, centres[1:] + 0.5 + [3, 4])
