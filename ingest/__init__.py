"""heightcast ingest: elevation files in, Terrarium height and colour tile sets out.

Data flows one way: file -> reader (``Grid``) -> reprojection -> tile set folder.
Nothing here imports the server or the renderer.
"""
