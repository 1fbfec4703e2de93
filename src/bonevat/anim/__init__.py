"""Evaluating animation: transform algebra, keyframe curves, node hierarchies."""
