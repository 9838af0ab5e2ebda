import pytest

from rt_engine.qft.design import evaluator_for, parse_description


@pytest.fixture(scope="session")
def ev_clipped():
    return evaluator_for(parse_description({"preset": "paper-clipped"}))


@pytest.fixture(scope="session")
def ev_model():
    return evaluator_for(parse_description({"preset": "paper-model"}))
