import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    # Two cores are shared by the test runner and MuJoCo; more torch threads only oversubscribe.
    torch.set_num_threads(1)
