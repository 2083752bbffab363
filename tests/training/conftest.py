"""Training tests run small models on a shared 2-core machine: one torch thread each avoids
oversubscription (and the tests' numbers do not depend on the core count)."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
