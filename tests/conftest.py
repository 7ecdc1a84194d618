"""Shared fixtures. Every behaviour is tested on simulated sweeps, made once per test session; where
the real KITTI sample is beside the checkout (../shared/data, or SELFVOXELO_SHARED_DATA), the same
tests also run on it (the `real` parameter), with the tests that only real data can answer
(`real_kitti`). Without it those are deselected, not skipped."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SELFVOXELO_SHARED_DATA", REPO.parent / "shared" / "data"))
HAS_REAL_KITTI = (SHARED_DATA / "kitti_sweeps").is_dir()

# The project's target machine has 2 cores; races in parallel kernels show at >1 thread.
torch.set_num_threads(2)


def pytest_addoption(parser):
    parser.addoption(
        "--device",
        default="cpu",
        help="the device tests/test_device.py compares with the CPU (cuda, cuda:N); cpu skips them",
    )


def pytest_configure(config):
    config.addinivalue_line("markers", "real_kitti: reads the real KITTI sample (deselected where it is absent)")


def pytest_report_header(config):
    if HAS_REAL_KITTI:
        return f"real KITTI sample: {SHARED_DATA}"
    return f"real KITTI sample: absent ({SHARED_DATA}); its tests are deselected"


def pytest_collection_modifyitems(config, items):
    if HAS_REAL_KITTI:
        return
    real = [item for item in items if reads_real_kitti(item)]
    if real:
        config.hook.pytest_deselected(items=real)
        items[:] = [item for item in items if not reads_real_kitti(item)]


def reads_real_kitti(item) -> bool:
    return item.get_closest_marker("real_kitti") is not None or "real_kitti" in getattr(item, "fixturenames", ())


@pytest.fixture(scope="session")
def device(request) -> torch.device:
    from selfvoxelo.devices import torch_device

    return torch_device(request.config.getoption("--device"))


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data (a test that calls this is marked `real_kitti`)."""
    path = SHARED_DATA.joinpath(*parts)
    assert path.exists(), f"shared data not available: {path}"
    return path


@pytest.fixture
def real_kitti() -> Path:
    """The real KITTI sample's root (a test that asks for it is deselected where it is absent)."""
    return shared_path("kitti_sweeps")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory) -> Path:
    """A short simulated urban sequence "00" (KITTI layout, with per-point labels), made once per run:
    the drive the simulated sample is sliced from."""
    from selfvoxelo.simulation.sample import simulate_drive

    return simulate_drive(tmp_path_factory.mktemp("sim"), labels=True)


@pytest.fixture(scope="session")
def sim_kitti(sim_root, tmp_path_factory) -> Path:
    """The simulated stand-in for the real sample: sequences 07 (slow) and 00 (at speed)."""
    from selfvoxelo.simulation.sample import slice_sequences

    return slice_sequences(sim_root, tmp_path_factory.mktemp("sim_kitti"))


# Parameters of a fixture that gives the simulated sample, and the real one where it is present.
SAMPLES = ["sim", pytest.param("real", marks=pytest.mark.real_kitti)]


def sample_for(request) -> Path:
    """The root of the sample a SAMPLES-parametrised fixture asks for."""
    if request.param == "real":
        return shared_path("kitti_sweeps")
    return request.getfixturevalue("sim_kitti")


def is_real(root: Path) -> bool:
    """Whether a sample root is the real KITTI sample (bounds that real data sets differ)."""
    return Path(root) == SHARED_DATA / "kitti_sweeps"


@pytest.fixture(params=SAMPLES)
def kitti_sweeps(request) -> Path:
    """A KITTI-layout root with sequences 07 (5 slow sweeps) and 00 (11 sweeps at speed): simulated,
    and the real sample where it is present."""
    return sample_for(request)


def run_cli(*args, **kwargs) -> subprocess.CompletedProcess:
    """`selfvoxelo ARGS` in a fresh process, its output captured."""
    return subprocess.run(
        [sys.executable, "-m", "selfvoxelo", *map(str, args)], capture_output=True, text=True, **kwargs
    )


def one_line_error(out: subprocess.CompletedProcess, *fragments: str) -> None:
    """The command failed with exit status 2 and one `error:` line holding every fragment."""
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in out.stderr, out.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
