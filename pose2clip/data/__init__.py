"""Motion data: sources, canonical poses, the pose store, encodings and sampling."""
