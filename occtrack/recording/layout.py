"""``docs/foxglove_layout.json``: a 3-D panel and plots of the error and the covariance trace.

Written in the format the Foxglove app exports and imports (Layouts, Import from file):
``configById`` (panel settings by panel id) and ``layout`` (the split tree). One layout serves
simulations and PF-UCLT runs: each plot has a series for both kinds of ``/metrics``.
``tests/test_recording_docs.py`` checks that the file in the repository is this one.
"""

from __future__ import annotations

import json

from occtrack.recording import topics


def _series(path: str, label: str) -> dict:
    return {"value": f"{topics.METRICS}.{path}", "enabled": True, "timestampMethod": "receiveTime", "label": label}


def layout() -> dict:
    """The layout as a JSON-ready dict."""
    scene = {
        "followTf": topics.WORLD,
        "followMode": "follow-none",
        "cameraState": {
            "distance": 9.0,
            "perspective": True,
            "phi": 50.0,
            "thetaOffset": 30.0,
            "target": [0.0, 0.0, 0.0],
            "targetOffset": [0.0, 0.0, 0.0],
            "fovy": 45.0,
            "near": 0.01,
            "far": 500.0,
        },  # fmt: skip
        "scene": {"enableStats": False, "transforms": {"showLabel": False, "axisScale": 0.3}},
        "topics": {
            topics.SCENE: {"visible": True},
            topics.PARTICLES: {
                "visible": True,
                "pointSize": 2.0,
                "colorMode": "colormap",
                "colorMap": "turbo",
                "colorField": "owner",
            },  # fmt: skip
            topics.TARGET_ESTIMATE: {"visible": False},
            topics.OBJECT_ESTIMATE: {"visible": False},
        },
        "layers": {
            "grid": {
                "visible": True,
                "layerId": "foxglove.Grid",
                "frameId": topics.WORLD,
                "size": 10,
                "divisions": 10,
                "lineWidth": 1,
                "color": "#248eff55",
                "position": [0, 0, 0],
                "rotation": [0, 0, 0],
                "order": 1,
            }
        },  # fmt: skip
        "transforms": {},
        "publish": {
            "type": "point",
            "poseTopic": "/move_base_simple/goal",
            "pointTopic": "/clicked_point",
            "poseEstimateTopic": "/initialpose",
            "poseEstimateXDeviation": 0.5,
            "poseEstimateYDeviation": 0.5,
            "poseEstimateThetaDeviation": 0.26179939,
        },  # fmt: skip
    }
    error = {
        "title": "tracking error [m]",
        "paths": [_series("error_m", "target error (simulation)"), _series("object_error_m", "object error (PF-UCLT)")],
        "showLegend": True,
        "legendDisplay": "floating",
        "xAxisVal": "timestamp",
        "isSynced": True,
    }
    trace = {
        "title": "trace of the position covariance [m^2]",
        "paths": [
            _series("target_cov_trace", "tr(Sigma_target) (simulation)"),
            _series("object_cov_trace", "object particles (PF-UCLT)"),
        ],
        "showLegend": True,
        "legendDisplay": "floating",
        "xAxisVal": "timestamp",
        "isSynced": True,
    }
    return {
        "configById": {"3D!scene": scene, "Plot!error": error, "Plot!trace": trace},
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row",
            "first": "3D!scene",
            "second": {"direction": "column", "first": "Plot!error", "second": "Plot!trace", "splitPercentage": 50},
            "splitPercentage": 65,
        },
    }


def layout_json() -> str:
    """The text of ``docs/foxglove_layout.json``."""
    return json.dumps(layout(), indent=2) + "\n"


if __name__ == "__main__":  # python3 -m occtrack.recording.layout > docs/foxglove_layout.json
    print(layout_json(), end="")
