"""Camera fields of view, occluder shadows and signed distances (paper Sec. III-D)."""

from occtrack.geometry.view import (
    ViewGeometry,
    availability,
    footprint_half_widths,
    shadow_disc,
    signed_distance_in_plane,
    signed_distance_to_rectangle,
    signed_distance_to_view,
)

__all__ = [
    "ViewGeometry",
    "availability",
    "footprint_half_widths",
    "shadow_disc",
    "signed_distance_in_plane",
    "signed_distance_to_rectangle",
    "signed_distance_to_view",
]
