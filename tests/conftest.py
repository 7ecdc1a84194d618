import os
from pathlib import Path

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SELFVOXELO_SHARED_DATA", REPO.parent / "shared" / "data"))

# The project's target machine has 2 cores; races in parallel kernels show at >1 thread.
torch.set_num_threads(2)


def pytest_addoption(parser):
    parser.addoption(
        "--device",
        default="cpu",
        help="the device tests/test_device.py compares with the CPU (cuda, cuda:N); cpu skips them",
    )


@pytest.fixture(scope="session")
def device(request) -> torch.device:
    from selfvoxelo.devices import torch_device

    return torch_device(request.config.getoption("--device"))


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data, or skip the test where that data is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not available: {path}")
    return path


@pytest.fixture
def kitti_sweeps() -> Path:
    return shared_path("kitti_sweeps")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory) -> Path:
    """A short simulated urban sequence "00" (KITTI layout, with per-point labels), made once per run."""
    from selfvoxelo.simulation import SimulationConfig, write_sequence

    root = tmp_path_factory.mktemp("sim")
    write_sequence(root, "00", frames=60, seed=11, config=SimulationConfig(profile="urban"), labels=True)
    return root
