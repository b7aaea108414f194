"""Measurement mode: every message is fused in order by the service's joint EKF, which must
match the simulator's EKF (predict with u, then sequential updates, the target's acceleration noise
adapted as in occtrack.maneuver) run in-process."""

import json

import numpy as np
import pytest

from occtrack.belief import initial_covariance
from occtrack.maneuver import ManeuverAdaptation, ManeuverSettings, predict_adapted, update_adapted
from occtrack.models import TeamModel
from occtrack.scenario import load_scenario
from occtrack.visibility import true_visibility
from server.client import PlannerClient
from server.measurements import decode_measurements, default_belief, measurement_message
from server.schema import SchemaError, build_scenario, decode_error_reply
from server.testing import running_service


def synthetic_run(steps=12, seed=1):
    """Truth, controls and truly visible measurements as the simulator makes them."""
    scenario = load_scenario("figure8")
    model = TeamModel.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    layout = model.layout
    truth = np.concatenate([np.asarray(scenario.quadrotors.start_positions()).reshape(-1), [0.3, 0.1, 0.2, 0.0]])
    messages = []
    for k in range(steps):
        u = rng.uniform(-0.5, 0.5, 3 * layout.n_quads)
        truth[layout.quads] += u * model.dt
        truth[layout.target] = model.transition[layout.target, layout.target] @ truth[layout.target]
        obs = []
        for index in np.flatnonzero(true_visibility(model, truth)):
            m = model.measurements[index]
            var = model.noise_variance(model.distance_sq(truth, m))
            obs.append((m.label, m.H @ truth + rng.normal(0.0, np.sqrt(var), 3)))
        messages.append((0.1 * (k + 1), u, obs))
    return scenario, model, messages


def local_ekf(model, mean, cov, messages):
    by_label = {m.label: m for m in model.measurements}
    adaptation = ManeuverAdaptation(ManeuverSettings())
    out = []
    for t, u, obs in messages:
        mean, cov = predict_adapted(model, mean, cov, u, adaptation)
        for label, z in obs:
            mean, cov = update_adapted(model, mean, cov, by_label[label], z, adaptation)
        out.append((t, mean, cov))
    return out


def test_message_schema_round_trip_and_errors():
    msg = measurement_message(
        0.5, [("global->q0", [0.4, 0.0, 2.6]), ("q1->target", [0.1, 0.2, -2.0])], u=np.zeros(9), method="chain"
    )
    again = decode_measurements(msg.encode())
    assert [m.label for m in again.measurements] == ["global->q0", "q1->target"] and again.u.shape == (3, 3)
    base = json.loads(msg.encode())
    for change, code in [
        ({"measurements": [{"camera": "q1", "body": "q1", "z": [0, 0, 0]}]}, "out_of_range"),
        ({"measurements": [{"camera": "sky", "body": "q1", "z": [0, 0, 0]}]}, "out_of_range"),
        ({"measurements": [{"camera": "q0", "body": "q1", "z": [0, 0]}]}, "wrong_dimension"),
        ({"u": [[0, 0]]}, "wrong_dimension"),
        ({"extra": 1}, "unknown_field"),
    ]:
        with pytest.raises(SchemaError) as info:
            decode_measurements(json.dumps({**base, **change}).encode())
        assert info.value.code == code


def test_service_fuses_every_message_in_order_and_plans():
    scenario, model, messages = synthetic_run()
    mean0, cov0 = default_belief(scenario, model)
    mean0[9:] = [0.3, 0.1, 0.2, 0.0]
    expected = local_ekf(model, mean0, cov0, messages)
    with running_service() as (svc, endpoint):
        with PlannerClient("meas", endpoint) as client, client.measurement_stream() as stream:
            assert stream.wait_ready(5.0)
            stream.put(measurement_message(0.0, [], init=(mean0, cov0), method="chain", scenario={"dt": 0.1}))
            for t, u, obs in messages:  # a burst, faster than the worker: none may be lost
                stream.put(measurement_message(t, obs, u=u, method="chain"))
            estimates = []
            while len(estimates) < len(messages) + 1:
                belief = stream.get_estimate(timeout=10.0)
                assert belief is not None, f"only {len(estimates)} estimates; errors {list(stream.errors)}"
                estimates.append(belief)
            cmd = None
            while cmd is None or cmd.t < messages[-1][0]:
                cmd = stream.get(timeout=10.0)
                assert cmd is not None
            assert cmd.u.shape == (3, 3)
    assert [e.t for e in estimates] == [0.0] + [m[0] for m in messages]
    for belief, (_t, mean, cov) in zip(estimates[1:], expected, strict=True):
        np.testing.assert_allclose(belief.mean, mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(belief.cov, cov, rtol=0, atol=1e-12)
    assert svc.stats.measurements_fused == len(messages) + 1 and not stream.errors


def test_default_initial_belief_and_out_of_order_errors():
    scenario, model, messages = synthetic_run(steps=2)
    with running_service() as (svc, endpoint):
        with PlannerClient("meas2", endpoint) as client, client.measurement_stream() as stream:
            assert stream.wait_ready(5.0)
            stream.put(measurement_message(0.0, [], method="hover", scenario={"dt": 0.1}))
            first = stream.get_estimate(timeout=10.0)
            scenario = build_scenario({"dt": 0.1}, None)
            model = TeamModel.from_scenario(scenario)
            mean, cov = default_belief(scenario, model)
            np.testing.assert_allclose(first.mean, mean)
            np.testing.assert_allclose(first.cov, initial_covariance(model, scenario))
            stream.put(measurement_message(0.0, [], u=np.zeros(9)))  # not after t = 0: refused
            stream.put(measurement_message(0.1, [("q5->target", [0, 0, 0])], u=np.zeros(9)))  # no q5
            stream.put(b"{}")
            deadline = 0
            while len(stream.errors) < 3 and deadline < 100:
                stream.get_estimate(timeout=0.1)
                deadline += 1
            codes = [
                decode_error_reply(json.dumps({"error": c, "message": m}).encode()).error for c, m in stream.errors
            ]
            assert codes == ["out_of_order", "out_of_range", "bad_version"], list(stream.errors)
            stream.put(measurement_message(0.1, [], u=np.zeros(9)))
            assert stream.get_estimate(timeout=10.0).t == 0.1


def test_a_resumed_team_keeps_its_learnt_acceleration_factor():
    """A team resumed from a stored belief (``init``) with the stored ``log_scale`` continues
    exactly as the estimator that never stopped, factor included (server --state)."""
    from server.measurements import TeamEstimator

    scenario, model, messages = synthetic_run(steps=14, seed=3)
    rng = np.random.default_rng(7)

    # A target that jinks: large observation offsets make the NIS exceed its mean.
    def jink(label, z):
        return z + (rng.normal(0.0, 0.3, 3) if label.endswith("target") else 0.0)

    messages = [(t, u, [(label, jink(label, z)) for label, z in obs]) for t, u, obs in messages]
    mean0, cov0 = default_belief(scenario, model)
    mean0[9:] = [0.3, 0.1, 0.2, 0.0]
    encoded = None  # the default scenario (synthetic_run uses figure8, whose model is the default)
    whole = TeamEstimator()
    whole.fuse(measurement_message(0.0, [], init=(mean0, cov0), method="chain", scenario=encoded))
    for t, u, obs in messages[:7]:
        belief = whole.fuse(measurement_message(t, obs, u=u, method="chain", scenario=encoded))
    assert whole.adaptation.log_scale > 0.0
    resumed = TeamEstimator()
    resumed.resume_log_scale = whole.adaptation.log_scale
    first = messages[7]
    start = np.concatenate([belief.quads.reshape(-1), belief.target])
    resumed.fuse(
        measurement_message(first[0], first[2], u=first[1], init=(start, belief.cov), method="chain", scenario=encoded)
    )
    whole.fuse(measurement_message(first[0], first[2], u=first[1], method="chain", scenario=encoded))
    for t, u, obs in messages[8:]:
        a = whole.fuse(measurement_message(t, obs, u=u, method="chain", scenario=encoded))
        b = resumed.fuse(measurement_message(t, obs, u=u, method="chain", scenario=encoded))
        np.testing.assert_allclose(b.cov, a.cov, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.target, a.target, rtol=0, atol=1e-12)
    assert resumed.adaptation.log_scale == whole.adaptation.log_scale
