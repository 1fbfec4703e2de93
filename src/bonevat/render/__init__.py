"""Rendering bakes: the crowd preview (wgpu, headless; Mesa lavapipe where there is no GPU)."""
