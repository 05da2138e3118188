"""Road detection in aerial frames and the fused global road map (thesis §3.2).

Modules
-------
kmeans
    Deterministic seeded k-means on colour with nearest-centre reuse between refits.
morphology
    The thesis's binary morphology chain (clean, erode, spur, open, thicken, dilate).
classifier
    Per-pixel features and a small numpy MLP road classifier (``model_v1.npz``).
detect
    Per-frame detector (``thesis`` | ``kmeans`` | ``default`` modes), seeds -> connected roads.
roadmap
    :class:`~gcs.roads.roadmap.RoadMapper`: log-odds fusion of frame masks in the mosaic frame.
vectorize
    Skeleton -> polylines -> GeoJSON, road polygons, coverage statistics.
"""
