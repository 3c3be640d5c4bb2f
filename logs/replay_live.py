"""The replay, live: a sink the simulators' recorders hand each flushed batch of uORB rows to.
Frames: NED world, FRD body, as :mod:`.replay`.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from .flight_log import TopicColumns
from .replay import ReplaySummary, log_arm, log_pose, spawn_viewer, vehicle_pose
from .replay_layout import replay_blueprint
from .replay_plots import log_plots, log_series_styles
from .replay_scene import log_vehicle_model


class BatchLog:
    """One batch of recorder rows ``{topic: {column: array}}`` with FlightLog's ``has``/``columns``."""

    def __init__(self, batches: dict[str, dict[str, np.ndarray]]) -> None:
        self.topics: dict[str, TopicColumns] = {}
        for topic, columns in batches.items():
            if len(columns.get("timestamp", ())):
                fields = {k: np.asarray(v) for k, v in columns.items()}
                self.topics[topic] = TopicColumns(
                    np.asarray(fields["timestamp"], dtype=np.float64) / 1e6, fields)
        self.logged_messages: list = []

    def has(self, topic: str, instance: int = 0) -> bool:
        return instance == 0 and topic in self.topics

    def columns(self, topic: str, instance: int = 0,
                fields: list[str] | None = None) -> TopicColumns:
        columns = self.topics[topic]
        if fields is None:
            return columns
        return TopicColumns(columns.time_s, {f: columns[f] for f in fields if f in columns})


class LiveReplay:
    """Streams recorder batches to a Rerun viewer while a simulator flies."""

    def __init__(self, rec: rr.RecordingStream, has_arm: bool = True) -> None:
        self.rec = rec
        self.summary = ReplaySummary(has_arm=has_arm)
        self.trail: list[np.ndarray] = []
        self.styled: set[str] = set()
        self.blueprint_sent = False
        log_vehicle_model(rec, None, np.zeros((1, 3)), None)

    def send(self, batches: dict[str, dict[str, np.ndarray]]) -> None:
        """Log one batch (topic -> columns, pyulog-flat names, ``timestamp`` µs since boot)."""
        log = BatchLog(batches)
        pose = vehicle_pose(log)
        entities = self.summary.entities
        before = dict(entities)
        log_pose(self.rec, *pose, self.summary, trail=False)
        log_arm(self.rec, log, self.summary)
        log_plots(self.rec, log, None, entities)
        for path, count in before.items():  # counts accumulate over batches
            if path in ("world/vehicle", "world/vehicle/arm", "world/trail"):
                entities[path] = entities.get(path, 0) + count
        if pose[1] is not None and len(pose[1]):
            self.trail.append(pose[1][:: max(1, len(pose[1]) // 50)])
            self.rec.set_time("time", duration=float(pose[0][-1]))
            self.rec.log("world/trail", rr.LineStrips3D([np.vstack(self.trail)],
                                                        colors=[[0, 200, 120]], radii=0.03))
        log_series_styles(self.rec, entities, self.styled)
        if not self.blueprint_sent and entities:
            self.rec.send_blueprint(replay_blueprint(self.summary), make_active=True)
            self.blueprint_sent = True

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def live_sink(spawn: bool = False, connect: str | None = None,
              application_id: str = "flatuav_live") -> LiveReplay:
    """A :class:`LiveReplay` streaming to a spawned viewer or to ``connect``
    (``rerun+http://HOST:PORT/proxy``).

    Notes
    -----
    Same entities, frames (NED world, FRD body) and layout as :mod:`.replay`; the trail grows with
    each batch. Use :func:`live_sink` with ``spawn=True`` (start a viewer) or ``connect=URL``.
    """
    rec = rr.RecordingStream(application_id)
    if connect:
        rec.connect_grpc(connect)
    elif spawn:
        spawn_viewer(rec)
    return LiveReplay(rec)
