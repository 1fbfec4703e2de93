"""bonevat: bone-level vertex animation textures.

Bake a skinned character's animation into a small texture of per-bone transforms (once per
skeleton), encode each mesh's skin into vertex attributes, and skin on the GPU.

Importing the package loads only numpy-level code; renderers and DCC bridges load on demand.
"""

from bonevat.errors import BonevatError, InputError

__version__ = "0.1.0"
__all__ = ["BonevatError", "InputError", "__version__"]
