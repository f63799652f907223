"""Exports of a plan or of a scenario's recovered state (SPEC 11): autopilot missions
(QGroundControl ``.plan``, ``QGC WPL 110``) and GIS layers (GeoJSON, KML).

:func:`mcres.export.folder.write_export` (``mcres.write_export``) writes one format into a
folder, atomically, with its ``index.csv``; :mod:`.missions` describes the state,
:mod:`.autopilot` and :mod:`.gis` write it.
"""
