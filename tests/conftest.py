import pytest

from autopilot.config import load_params


@pytest.fixture(scope="session")
def paper_params():
    return load_params(profile="paper")


@pytest.fixture(scope="session")
def realistic_params():
    return load_params(profile="realistic")
