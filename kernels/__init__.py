"""Warp kernels of morph-warp. Each module: ``@wp.func`` math, a thin ``@wp.kernel`` and a Python
launcher that validates shapes and takes ``device``. Each kernel has a numpy reference in the same
module (``*_numpy``) and a parity test."""
