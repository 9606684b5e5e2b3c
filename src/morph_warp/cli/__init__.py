"""The ``morph-warp`` command line. Heavy imports happen inside the commands so ``--help`` is instant."""
