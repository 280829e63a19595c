"""Shared, session-wide fixtures: the shipped airport, rules and planner
parameters, and one cost map built from them (building takes a few seconds)."""
from __future__ import annotations

import math

import pytest

from companion.airspace.airport import PatternRules, load_airport
from companion.sorts import load_planner_params, CostMap
from companion.sorts import PlanningContext


@pytest.fixture(scope="session")
def airport():
    return load_airport()


@pytest.fixture(scope="session")
def rules():
    return PatternRules.load()


@pytest.fixture(scope="session")
def params():
    return load_planner_params()


@pytest.fixture(scope="session")
def costmap(airport, rules, params):
    return CostMap.build(airport, rules, params.costmap)


@pytest.fixture
def ctx(params, airport, rules, costmap):
    return PlanningContext(params, airport, rules, costmap)


def deg(x):
    return math.radians(x)
