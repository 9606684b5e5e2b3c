"""Shared fixtures: the real generator outputs in ../shared/data (skipped where absent)."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """``checkpoint.pt`` of the tiny training run of ``tests/_tiny.py``, trained once per session; tests only read it."""
    from _tiny import train_tiny_checkpoint

    return train_tiny_checkpoint(tmp_path_factory.mktemp("tiny") / "train")


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch intra-op thread for a module of tiny networks: on the shared 2-core CI machine a second
    thread only adds waiting (50x slower steps measured). Use with ``pytest.mark.usefixtures``."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
