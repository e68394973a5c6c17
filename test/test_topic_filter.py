"""Which topics a recorder records (``biped_gait.ros.topic_filter``)."""

import pytest

from biped_gait.ros.topic_filter import compile_patterns, is_hidden, TopicFilter


def test_an_exact_name_matches_even_with_regex_characters():
    """A pattern equal to the name matches it, even with regex metacharacters."""
    assert TopicFilter(include=['/a+b']).wanted('/a+b')


def test_a_regular_expression_must_match_the_whole_name():
    """A regular expression matches the full name, not a part of it."""
    topics = TopicFilter(include=['/bench/.*'])
    assert topics.wanted('/bench/chatter') and not topics.wanted('/x/bench/chatter')


def test_empty_include_takes_every_visible_topic_but_no_hidden_one():
    """No include patterns: every topic but the hidden ones."""
    topics = TopicFilter()
    assert topics.wanted('/joint_states') and not topics.wanted('/_internal/state')


def test_a_hidden_topic_is_recorded_when_included():
    """A hidden topic is wanted when an include pattern names it."""
    assert TopicFilter(include=['/_internal/.*']).wanted('/_internal/state')


def test_exclude_wins_over_include():
    """A topic both included and excluded is not wanted."""
    topics = TopicFilter(include=['/bench/.*'], exclude=['/bench/left_out'])
    assert topics.wanted('/bench/kept') and not topics.wanted('/bench/left_out')


def test_an_invalid_pattern_is_an_error_naming_it():
    """An invalid regular expression is a ValueError that names the pattern."""
    with pytest.raises(ValueError, match=r"'/a\(b'"):
        compile_patterns(['/ok', '/a(b'])


def test_hidden_means_a_part_starting_with_underscore():
    """Hidden: one part of the name starts with an underscore."""
    assert is_hidden('/a/_b/c') and not is_hidden('/a/b_c')
