"""heightcast server: catalogue, uploads, ingest jobs, tile serving, headless rendering."""
