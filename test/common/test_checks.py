"""The one validation vocabulary (mt_robot.common.checks): rules, their words, the refusal."""
import math

import pytest

from mt_robot.common import checks
from mt_robot.common.checks import NotAllowed, Rule


def test_a_refusal_names_the_input_the_value_and_what_is_allowed():
    with pytest.raises(NotAllowed) as info:
        checks.NOISE.check("b", 1.5)
    assert str(info.value) == "b = 1.5 is not allowed; expected a number in [0, 1)"
    assert (info.value.name, info.value.value, info.value.allowed) == \
        ("b", 1.5, "a number in [0, 1)")
    assert isinstance(info.value, ValueError)


def test_check_returns_an_allowed_value():
    assert checks.POSITIVE.check("gamma", 2.5) == 2.5


def test_a_string_value_is_shown_quoted():
    with pytest.raises(NotAllowed, match=r"^v_open = 'fast' is not allowed; expected a "
                                         r"finite number > 0$"):
        checks.POSITIVE.check("v_open", "fast")


def test_check_raises_the_error_class_the_caller_gives():
    class FileValueError(NotAllowed):
        pass
    with pytest.raises(FileValueError, match="^x = -1 is not allowed"):
        checks.NON_NEGATIVE.check("x", -1, FileValueError)


def test_refusal_words_a_value_after_its_name():
    assert checks.refusal("'2.5'", "an integer >= 1") == \
        "'2.5' is not allowed; expected an integer >= 1"
    assert checks.not_allowed("n", "2.5", "an integer >= 1") == \
        "n = '2.5' is not allowed; expected an integer >= 1"


@pytest.mark.parametrize("rule, allowed", [
    (checks.number(), "a finite number"),
    (checks.number(0), "a finite number >= 0"),
    (checks.number(0, open_low=True), "a finite number > 0"),
    (checks.number(high=5, open_high=True), "a finite number < 5"),
    (checks.number(high=5), "a finite number <= 5"),
    (checks.number(0.2, 20.0, unit="s"), "a number from 0.2 to 20.0 s"),
    (checks.number(0, 0.01, open_low=True, unit="s"), "a number in (0, 0.01] s"),
    (checks.number(0, 1, open_high=True), "a number in [0, 1)"),
    (checks.number(0.1, open_low=True, unit="N", low_name="contact_off_force"),
     "a finite number > contact_off_force (0.1) N"),
    (checks.integer(), "an integer"),
    (checks.integer(0), "an integer >= 0"),
    (checks.integer(high=9), "an integer <= 9"),
    (checks.integer(1, 16), "an integer from 1 to 16"),
    (checks.one_of(["uniform", "normal"]), "one of ['uniform', 'normal']"),
    (checks.BOOLEAN, "true or false"),
])
def test_rule_makers_word_ranges_alike(rule, allowed):
    assert rule.allowed == allowed


@pytest.mark.parametrize("rule, good, bad", [
    (checks.NOISE, [0, 0.0, 0.999], [1.0, -0.1, math.nan, math.inf, "0.5", True, None]),
    (checks.PROBABILITY, [0.5, 1e-9], [0.0, 1.0]),
    (checks.UNIT_INTERVAL, [0.0, 1.0, 0.5], [1.0001, -1e-9]),
    (checks.POSITIVE, [1e-300, 3, 2.5], [0, 0.0, -1, math.inf, math.nan, False]),
    (checks.NON_NEGATIVE, [0, 0.0, 7], [-1e-12, math.inf]),
    (checks.FINITE, [-1e300, 0, 1e300], [math.inf, -math.inf, math.nan, "1"]),
    (checks.number(0, 0.01, open_low=True), [0.01, 1e-6], [0.0, 0.0100001]),
    (checks.POSITIVE_INT, [1, 10**12], [0, -1, 1.0, 1.5, True, "1"]),
    (checks.SEED, [0, 5], [-1, 0.0, False]),
    (checks.integer(1, 16), [1, 16], [0, 17]),
    (checks.one_of(["uniform", "normal"]), ["uniform", "normal"], ["cauchy", "", 1, None]),
    (checks.one_of([1, -1]), [1, -1], [0, True, 1.0]),
    (checks.BOOLEAN, [True, False], [0, 1, "true", None]),
])
def test_rules_allow_exactly_their_values(rule, good, bad):
    assert [value for value in good if not rule.test(value)] == []
    assert [value for value in bad if rule.test(value)] == []


def test_a_rule_of_its_own_words_its_refusal_the_same_way():
    buses = Rule("a non-empty list of distinct bus names",
                 lambda v: isinstance(v, list) and bool(v) and len(set(v)) == len(v))
    with pytest.raises(NotAllowed, match=r"^buses = \['a', 'a'\] is not allowed; expected a "
                                         r"non-empty list of distinct bus names$"):
        buses.check("buses", ["a", "a"])


def test_an_explained_rule_says_why_and_tests_the_same():
    rule = checks.number(high=0).explained("0 is the stance pose")
    assert rule.allowed == "a finite number <= 0 (0 is the stance pose)"
    assert rule.test(-0.2) and not rule.test(0.1)
