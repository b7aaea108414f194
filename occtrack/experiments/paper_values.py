"""Published figures of Hausman et al. 2016, Table I (3 quadrotors, 10 runs), for comparison.

Values are (mean, std) in metres: ``max`` is the maximum tracking error of a run averaged
over runs, ``mean`` the tracking error averaged over all steps and runs.
"""

TABLE1 = {
    "figure8": {
        "level-based": {"max": (0.016, 0.024), "mean": (0.0030, 0.0036)},
        "lattice": {"max": (0.41, 1.00), "mean": (0.037, 0.073)},
        "random": {"max": (0.027, 0.028), "mean": (0.0035, 0.0044)},
        "no-occlusion": {"max": (0.0061, 0.0072), "mean": (0.0021, 0.0010)},
        "ours": {"max": (0.0037, 0.0050), "mean": (0.0012, 0.00071)},
    },
    "spiral": {
        "level-based": {"max": (0.017, 0.018), "mean": (0.0010, 0.0027)},
        "lattice": {"max": (0.070, 0.14), "mean": (0.0055, 0.014)},
        "random": {"max": (0.028, 0.061), "mean": (0.0020, 0.0043)},
        "no-occlusion": {"max": (0.011, 0.027), "mean": (0.0018, 0.0013)},
        "ours": {"max": (0.0015, 0.00088), "mean": (0.00052, 0.00023)},
    },
    "random_walk": {
        "level-based": {"max": (0.0065, 0.013), "mean": (0.00091, 0.0011)},
        "lattice": {"max": (0.0071, 0.018), "mean": (0.0012, 0.00090)},
        "random": {"max": (0.15, 0.44), "mean": (0.0030, 0.014)},
        "no-occlusion": {"max": (0.018, 0.033), "mean": (0.0021, 0.0024)},
        "ours": {"max": (0.0042, 0.011), "mean": (0.00063, 0.00034)},
    },
}
