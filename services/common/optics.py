"""Pinhole camera helpers shared by every service that turns pixels into bearings.

Bearings are positive to the left (REP 103); column 0 is the left of the scene, so a
pixel left of the centre has a positive bearing. Pixel coordinates are continuous: the
centre of column i is u = i + 0.5.
"""

import math


def focal_px(size_px: float, fov_rad: float) -> float:
    """Focal length in pixels for an image `size_px` wide (or high) spanning `fov_rad`."""
    return (size_px / 2.0) / math.tan(fov_rad / 2.0)


def pixel_to_bearing(u: float, width: float, hfov: float) -> float:
    """Horizontal bearing (rad, + left) of continuous pixel column u."""
    return math.atan((width / 2.0 - u) / focal_px(width, hfov))


def bearing_to_pixel(bearing: float, width: float, hfov: float) -> float:
    """Continuous pixel column of a horizontal bearing (rad, + left)."""
    return width / 2.0 - focal_px(width, hfov) * math.tan(bearing)


def pixel_to_elevation(v: float, height: float, vfov: float) -> float:
    """Elevation (rad, + up) of continuous pixel row v."""
    return math.atan((height / 2.0 - v) / focal_px(height, vfov))


def elevation_to_pixel(elevation: float, height: float, vfov: float) -> float:
    """Continuous pixel row of an elevation (rad, + up)."""
    return height / 2.0 - focal_px(height, vfov) * math.tan(elevation)
