"""Zenoh services of occtrack and their Python clients (protocol: ``docs/protocol.md``).

``server.schema`` (plan messages), ``server.measurements`` (measurement mode, per-team EKF),
``server.estimator_schema`` (PF-UCLT messages), ``server.keys`` (key expressions, team
names), ``server.config`` (safe session settings), ``server.service_base`` (session
lifecycle and error counts of both services), ``server.planner_service`` (``occtrack serve
planner``) with ``server.jobs`` (its queues), ``server.team_cache`` (its per-team planners)
and ``server.deadline`` (its time budget), ``server.estimator_service``
(``occtrack serve estimator``), ``server.client`` (``PlannerClient``),
``server.estimator_client`` (``EstimatorClient``, ``RobotPublisher``),
``server.remote_planner`` (``simulate --via-zenoh``), ``server.agent_service`` (``occtrack serve
agent``: one quadrotor of a decentralised team) with ``server.agent_links`` (plans, liveliness),
``server.agent_schema`` (its messages) and ``server.agent_client`` (the simulator's side,
``simulate --via-zenoh --agents``), ``server.certs`` (test certificates),
``server.bench`` (``occtrack bench service``), ``server/configs/`` (mTLS + ACL examples).
"""
