"""heightcast ingest: elevation files in, Terrarium height and colour tile sets out.

Data flows one way: file -> reader (``Grid``) -> reprojection -> tile set folder.
Nothing here imports the server, the renderer or ``usdexport`` (which reads finished sets).

Modules, by job:

- facts: ``units`` (feet, WGS 84, the Web Mercator sphere), ``errors`` (the ``IngestError`` tree);
- readers: ``sources`` (which reader, by content), ``usgsdem`` (+ ``_usgsdem_fields``), ``geotiff``,
  ``images``, ``lazygrid``, all returning ``grid.Grid``; ``colour_image`` (a ``--color`` image);
- frames: ``crs`` (datums, units, EPSG), ``stateplane`` (SPCS zones), ``reproject`` (source <->
  lon/lat, warping to tiles, through the C++ ``_geo``);
- tiles and sets: ``tiles`` (XYZ math, Terrarium), ``pyramid`` (the zooms, lower zooms, the zoom
  that fits), ``tileset`` (the folder, its JSON, reading it back), ``png``, ``pmtiles`` and
  ``pmtiles_tileset``;
- colour: ``colour`` (ramps, hillshade);
- running: ``pipeline`` (``run_ingest``), ``executor`` (where tasks run), ``samples``,
  ``fractal``, ``synthetic``;
- command line: ``cli`` (ingest, info), ``convert_cli`` (convert), ``cli_options`` (option parsers
  every heightcast subcommand shares).
"""
