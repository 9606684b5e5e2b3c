"""Package data of morph-warp: the SMPL skeleton table, the generated humanoid MJCF, bundled samples."""

from importlib import resources
from pathlib import Path


def asset_path(name: str) -> Path:
    """Filesystem path of a bundled asset file (works for editable installs and wheels)."""
    return Path(str(resources.files(__name__).joinpath(name)))
