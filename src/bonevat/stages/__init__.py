"""The bake's stages, in the order :func:`bonevat.bake.bake` runs them.

Each stage is a function from the data of the stages before it to one dataclass of its own:

1. :mod:`~bonevat.stages.inputs` — check the options, read the sources into one character, pick
   the clips and the influence layout (:class:`Inputs`);
2. :mod:`~bonevat.stages.grids` — each clip's frame grid: a rate chosen by measurement, or the one
   ``--fps`` forces (:class:`ClipGrid`);
3. :mod:`~bonevat.stages.poses` — sample every bone at every frame (:func:`sample`);
4. :mod:`~bonevat.stages.skins` — pack each mesh's skin into vertex attributes, weights rounded
   for positions over the sampled poses, and the sizes the tolerances are relative to
   (:class:`Skins`);
5. :mod:`~bonevat.stages.poses` again — take the root's ground motion out when the bake extracts
   it (:class:`Poses`);
6. :mod:`~bonevat.stages.texels` — encode the poses as the mode's texels and lay out the texture
   (:class:`Texels`);
7. :mod:`~bonevat.stages.precision` — round the texture to each candidate precision, measure every
   candidate in one pass and keep the first within tolerance (:class:`Measured`);
8. :mod:`~bonevat.stages.report` — the warnings of what the bake could not hold;
9. :mod:`~bonevat.stages.result` — the clips as stored and the :class:`~bonevat.baked.BakeResult`.

A new feature is a new stage (or a new field of one stage's output), not another branch of bake().
"""
