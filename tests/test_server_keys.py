"""Key expressions, error codes and the typed choices of ``server``: wire strings unchanged."""

import json
from typing import get_args

import pytest

from server.errors import ERROR_CODES, ErrorCode, SchemaError
from server.jobs import JobKind
from server.keys import (
    RobotLeaf,
    TeamLeaf,
    every_team_key,
    is_prefix,
    is_team_name,
    robot_base,
    robot_key,
    team_key,
    team_of,
)


def test_team_keys_are_the_documented_strings():
    assert team_key("occtrack", "team1", TeamLeaf.PLAN) == "occtrack/team1/plan"
    assert team_key("a/b", "t", TeamLeaf.ALIVE) == "a/b/t/alive/planner"
    assert every_team_key("occtrack", TeamLeaf.MEASUREMENTS) == "occtrack/*/measurements"
    leaves = {leaf.value for leaf in TeamLeaf}
    assert leaves == {"plan", "belief", "measurements", "cmd", "estimate", "error", "alive/planner", "release"}


def test_robot_keys_are_the_documented_strings():
    assert robot_base("occtrack", "t") == "occtrack/t/robot"
    assert robot_key("occtrack", "t", 2, RobotLeaf.ODOM) == "occtrack/t/robot/2/odom"
    assert robot_key("occtrack", "t", "*", RobotLeaf.ESTIMATE) == "occtrack/t/robot/*/estimate"
    assert robot_key("p", "t", 1, RobotLeaf.ALIVE) == "p/t/robot/1/alive/estimator"


def test_team_of_reads_one_team_and_refuses_the_rest():
    assert team_of("occtrack", "occtrack/team-1.a/belief", TeamLeaf.BELIEF) == "team-1.a"
    assert team_of("a/b", "a/b/x/plan", TeamLeaf.PLAN) == "x"
    wrong = (
        "occtrack/*/plan",  # a wildcard
        "occtrack/a/b/plan",  # two chunks
        "other/t/plan",
        "occtrack/t/cmd",
        "occtrack/plan",  # no team
        "occtrack/_t/plan",  # a team may not start with '_'
    )
    for key in wrong:
        with pytest.raises(SchemaError) as caught:
            team_of("occtrack", key, TeamLeaf.PLAN)
        assert caught.value.code == "bad_key", key
        assert "must be occtrack/<team>/plan" in caught.value.message


def test_team_and_prefix_rules():
    assert is_team_name("a" * 64) and not is_team_name("a" * 65)
    assert not is_team_name("") and not is_team_name("-a") and not is_team_name("a/b") and not is_team_name("a*")
    assert is_prefix("occtrack") and is_prefix("site/a_b.c-d")
    assert not is_prefix("") and not is_prefix("a//b") and not is_prefix("a/") and not is_prefix("a/*")


def test_enum_choices_keep_their_wire_strings():
    for choice in (*TeamLeaf, *RobotLeaf, *JobKind):
        assert str(choice) == f"{choice}" == choice.value
        assert json.dumps({"k": choice}) == json.dumps({"k": choice.value})
    assert [kind.value for kind in JobKind] == ["query", "belief", "measurements", "release"]


def test_error_code_type_lists_every_error_code():
    assert list(get_args(ErrorCode)) == list(ERROR_CODES)
    with pytest.raises(ValueError):
        SchemaError("no_such_code", "a bug")  # type: ignore[arg-type]
    assert SchemaError("busy", "full").payload() == b'{"error":"busy","message":"full"}'


def test_names_importers_used_before_the_split_still_work():
    import server.errors
    import server.keys
    import server.team_cache
    from server.client import BeliefStream, PlannerClient, ServiceError, ServiceTimeout  # noqa: F401
    from server.estimator_client import EstimatorClient, RobotPublisher  # noqa: F401
    from server.planner_service import (  # noqa: F401
        PREFIX_PATTERN,
        TEAM_PATTERN,
        PlannerService,
        ServiceSettings,
        ServiceStats,
        default_method,
        serve,
    )
    from server.schema import ERROR_CODES as schema_codes
    from server.schema import ErrorReply, decode_error_reply
    from server.schema import SchemaError as schema_error

    assert PREFIX_PATTERN is server.keys.PREFIX_PATTERN and TEAM_PATTERN is server.keys.TEAM_PATTERN
    assert default_method is server.team_cache.default_method
    assert schema_codes is server.errors.ERROR_CODES and schema_error is server.errors.SchemaError
    assert ErrorReply is server.errors.ErrorReply and decode_error_reply is server.errors.decode_error_reply
