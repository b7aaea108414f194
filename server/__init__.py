"""Zenoh services of occtrack and their Python clients (protocol: ``docs/protocol.md``).

``server.schema`` (messages), ``server.config`` (safe session settings),
``server.planner_service`` (``occtrack serve planner``), ``server.client`` (``PlannerClient``).
"""
