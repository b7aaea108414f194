"""Foxglove scenes and MCAP recordings of simulations and PF-UCLT runs (issue 14).

Modules, each with one job (the Foxglove SDK and ``rosbags`` are the optional ``viz`` extra,
imported only by the modules that need them, never at package import):

* :mod:`~occtrack.recording.topics`: every topic name and the JSON schemas of ``/metrics``;
* :mod:`~occtrack.recording.scene`: geometry of the team's scene (frusta, footprints, ground
  shadows, covariance ellipses, planned paths), pure numpy over :mod:`occtrack.geometry`;
* :mod:`~occtrack.recording.entities`: Foxglove primitives (discs, spheres, lines, clouds);
* :mod:`~occtrack.recording.ros2`: ROS 2 messages, CDR-encoded with ``rosbags``;
* :mod:`~occtrack.recording.sink`: one Foxglove context feeding an MCAP file and/or a live
  WebSocket endpoint, with a channel per topic;
* :mod:`~occtrack.recording.team`: the quadrotor team of one simulation step;
* :mod:`~occtrack.recording.particles`: the PF-UCLT team (robots, landmarks, particles).

The team side (``team``, ``scene``) uses the planner's science, the PF-UCLT side
(``particles``) does not, so both import-linter contracts of ``pyproject.toml`` hold.
"""
