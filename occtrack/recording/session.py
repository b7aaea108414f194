"""Recording and live-serving a series of simulation runs (``occtrack simulate --record/--live``).

One :class:`~occtrack.recording.sink.Sink` serves the whole series live (clients stay
connected from run to run); each run gets its own MCAP file. With ``realtime`` a run is paced
to its simulated clock (step ``k`` is shown no earlier than ``k dt`` after the run's start).
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from occtrack.recording import topics
from occtrack.recording.sink import LiveSettings, Sink, run_record_path
from occtrack.recording.team import TeamRecorder


@dataclass(frozen=True)
class VizSettings:
    """What ``simulate`` records or serves; every field off by default."""

    record: Path | None = None  # FILE.mcap (FILE_<seed>.mcap per run when there are several)
    overwrite: bool = False  # replace existing recordings
    live: LiveSettings | None = None  # serve the runs live
    realtime: bool = False  # pace each run to its simulated clock

    @property
    def enabled(self) -> bool:
        return self.record is not None or self.live is not None


class TeamSession:
    """The sink of a series of runs; :meth:`run` gives one run's simulator observer."""

    def __init__(self, scenario, settings: VizSettings, runs: int) -> None:
        self.scenario, self.settings, self.runs = scenario, settings, runs
        self.sink = Sink(settings.live, metrics_schema=topics.TEAM_METRICS_SCHEMA)
        if settings.live is not None:
            print(
                f"live view: ws://{settings.live.host}:{self.sink.port} (Foxglove: Open connection, "
                "Foxglove WebSocket; layout docs/foxglove_layout.json)",
                file=sys.stderr,
                flush=True,
            )

    @contextlib.contextmanager
    def run(self, seed: int) -> Iterator[Callable]:
        """The observer of run ``seed``: records to its file, serves live, paces if asked."""
        if self.settings.record is not None:
            path = run_record_path(self.settings.record, seed, self.runs)
            self.sink.start_recording(path, self.settings.overwrite)
        # Live clients see wall-clock stamps (their clock); files start at the run's t = 0.
        origin = time.time_ns() if self.settings.live is not None else 0
        recorder = TeamRecorder(self.scenario, self.sink, origin_ns=origin)
        started = time.monotonic()

        def observe(log, k: int, plan) -> None:
            recorder(log, k, plan)
            if self.settings.realtime:
                time.sleep(max(0.0, started + k * self.scenario.dt - time.monotonic()))

        try:
            yield observe
        finally:
            self.sink.stop_recording()

    def close(self) -> None:
        self.sink.close()

    def __enter__(self) -> TeamSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
