"""Mesh LODs on the one bone texture: generated (:mod:`bonevat.lod.generate`, through
:mod:`bonevat.lod.simplify`) or authored in the source (:mod:`bonevat.lod.authored`), gathered
into levels (:mod:`bonevat.lod.levels`) that bonevat.output writes as ``<name>_LOD<k>.glb``."""
