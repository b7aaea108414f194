"""Zenoh services of occtrack and their Python clients (protocol: ``docs/protocol.md``).

``server.schema`` (plan messages), ``server.measurements`` (measurement mode, per-team EKF),
``server.estimator_schema`` (PF-UCLT messages), ``server.config`` (safe session settings),
``server.planner_service`` (``occtrack serve planner``), ``server.estimator_service``
(``occtrack serve estimator``), ``server.client`` (``PlannerClient``),
``server.estimator_client`` (``EstimatorClient``, ``RobotPublisher``),
``server.remote_planner`` (``simulate --via-zenoh``), ``server.certs`` (test certificates),
``server.bench`` (``occtrack bench service``), ``server/configs/`` (mTLS + ACL examples).
"""
