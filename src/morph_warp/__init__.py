"""morph-warp: physics refinement of generated human motion (the Morph method) on Newton and Warp.

Layers (each depends only on those before it):
``motion`` (numpy) -> ``kernels`` (Warp) -> ``metrics`` -> ``sim`` (Newton) -> ``cli``.
"""

__version__ = "0.1.0"
