import pytest

from rt_engine.core.qft.design import evaluator_for, parse_description


@pytest.fixture(scope="session")
def ev_clipped():
    return evaluator_for(parse_description({"preset": "paper-clipped"}))


@pytest.fixture(scope="session")
def ev_model():
    return evaluator_for(parse_description({"preset": "paper-model"}))


@pytest.fixture(scope="session")
def ev_clipped_grid():
    """The paper-clipped preset on its 5 × 5 parameter grid (the closed form is tested on given points)."""
    return evaluator_for(parse_description({"preset": "paper-clipped", "template": "grid"}))


@pytest.fixture(scope="session")
def ev_model_grid():
    return evaluator_for(parse_description({"preset": "paper-model", "template": "grid"}))
