"""USD export: a sink that reads finished tile sets (or any grid ``ingest`` reads) and writes a
decimated, textured USD terrain mesh.

- ``usdexport.terrain``: the terrain in a local east/north/up frame, and ``export_usd`` (the stage);
- ``usdexport.decimate``: exact-error RTIN decimation (its kernel is ``ingest._geo.rtin_errors``);
- ``usdexport.cli``: ``heightcast export-usd``.

Imports ``ingest`` (readers, tile sets, colour ramps, the C++ extension); ``ingest`` never imports it.
"""
