"""HTTP routes, one module per resource: datasets (+ upload), jobs (+ events), tiles, the viewer."""
