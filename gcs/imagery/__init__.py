"""Imagery: geotag ingest, nadir correction, continuous mosaic, GPS-mesh georeference.

Public API (see each module): :func:`gcs.imagery.exif.parse_geotag`,
:class:`gcs.imagery.camera.Camera`, :class:`gcs.imagery.mosaic.Mosaicker`,
:func:`gcs.imagery.georef_fit.fit_georeference`, :mod:`gcs.imagery.pipeline`
and :mod:`gcs.imagery.ingest`.
"""
