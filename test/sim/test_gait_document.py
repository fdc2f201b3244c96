"""mt_sim_bridge.sim.gait_document: the period and the end of the start ramp read from
gait_node's gait_parameters, and what is ignored."""
from __future__ import annotations

import json

import pytest

from mt_sim_bridge.sim.gait_document import GaitDocument


def test_the_figures_of_a_running_gait():
    document = GaitDocument.parse(json.dumps({"period": 2.0, "start_time": 1.5,
                                              "ramp_time": 0.75, "running": True}))
    assert document.period() == 2.0 and document.steady_start() == 2.25


def test_integers_are_numbers_and_a_missing_ramp_is_none():
    document = GaitDocument.parse('{"period": 3, "start_time": 1}')
    assert document.period() == 3.0 and document.steady_start() == 1.0


@pytest.mark.parametrize("text", ["not json", "[1, 2]", '"period"', "null", ""])
def test_a_message_that_is_not_a_json_object_is_ignored(text):
    assert GaitDocument.parse(text) is None


@pytest.mark.parametrize("period", [0, -1.0, None, "2.0", True, "NaN", "Infinity"])
def test_a_period_that_is_not_a_positive_finite_number_is_unknown(period):
    text = json.dumps({"period": period}).replace('"NaN"', "NaN") \
        .replace('"Infinity"', "Infinity")
    assert GaitDocument.parse(text).period() is None


@pytest.mark.parametrize("values", [
    {},                                     # nothing known yet
    {"start_time": None},                   # the gait has not started
    {"start_time": 1.0, "ramp_time": "1"},  # not a number
    {"start_time": False},
])
def test_without_a_started_gait_the_steady_start_is_unknown(values):
    assert GaitDocument(values).steady_start() is None


def test_an_empty_document_knows_nothing():
    assert GaitDocument().period() is None and GaitDocument().steady_start() is None
