"""The Python examples of docs/protocol.md run as they are, against a planning service on a free
loopback port (the only change: the endpoint)."""

import contextlib
import io
import re
from pathlib import Path

import numpy as np

from server.testing import running_service

PAGE = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
DOC_ENDPOINT = '"tcp/127.0.0.1:7447"'


def _blocks(section: str) -> list[str]:
    """The ```python blocks of the ``## section`` of the page."""
    text = PAGE.read_text(encoding="utf-8")
    body = text.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", body, flags=re.S)


def _run(code: str, endpoint: str, namespace: dict) -> str:
    assert DOC_ENDPOINT in code or "ENDPOINT" in code
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code.replace(DOC_ENDPOINT, f'"{endpoint}"'), str(PAGE), "exec"), namespace)
    return out.getvalue()


def test_the_client_examples_run():
    plan, stream = _blocks("Examples")[:2]
    assert "PlannerClient" in plan and "client.stream()" in stream
    with running_service() as (_, endpoint):
        namespace: dict = {}
        printed = _run(plan, endpoint, namespace)
        assert namespace["reply"].u.shape == (3, 3) and namespace["reply"].status == "ok", printed
        printed = _run(stream, endpoint, namespace)
    assert printed.strip() == "deque([], maxlen=100)"  # stream.errors: no belief was refused


def test_the_measurement_mode_example_runs_and_fuses():
    (code,) = [b for b in _blocks("Measurement mode") if "measurement_stream" in b]
    with running_service() as (_, endpoint):
        namespace: dict = {}
        printed = _run(code, endpoint, namespace)
    lines = printed.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("t = 0.0:") and lines[1].startswith("t = 0.1:"), printed
    belief = namespace["belief"]
    # one Kalman update of the prior x = 0.4 m towards the global camera's 0.41 m: strictly between
    assert 0.4 < belief.mean[0] < 0.41
    # u = 0 and a diagonal prior: the other quadrotors stay put; the target moves on at its velocity
    np.testing.assert_allclose(belief.mean[3:9], namespace["mean"][3:9], atol=1e-12)
    np.testing.assert_allclose(belief.mean[9:11], namespace["mean"][9:11] + 0.1 * namespace["mean"][11:13], atol=1e-9)
    assert namespace["cmd"].u.shape == (3, 3)
