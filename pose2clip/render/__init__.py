"""Rendering poses and encoding the renders with CLIP."""
