"""Mesh levels of detail: simplified meshes skinned by the one bone texture, and their measured error."""
