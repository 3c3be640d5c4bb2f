"""uORB-named topics a reader builds from another autopilot's own messages (MAVLink, DataFlash), so
the analysis and the replay read every log by the same names. Frames PX4's: NED, FRD, SI units.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .flight_log import TopicInfo

Columns = dict[str, np.ndarray]
#: ``get(message, instance)``: the columns of one of the log's own topics, None when absent.
Getter = Callable[[str, int], Columns | None]


@dataclass(frozen=True)
class Derivation:
    """uORB ``topic``/``instance`` built by ``build(get)`` from the log's ``source``/``source_instance``."""

    topic: str
    source: str
    build: Callable[[Getter], Columns]
    instance: int = 0
    source_instance: int = 0


def add_derived(topics: list[TopicInfo],
                derivations: list[Derivation]) -> tuple[list[TopicInfo], dict[tuple[str, int], Derivation]]:
    """The topic list with the derived topics added (sorted), and the derivations by (topic, instance).

    A derived topic takes the count, rate and schema of its source; one the log already has under
    that name is left as it is.
    """
    by_key = {(t.name, t.instance): t for t in topics}
    out, used = list(topics), {}
    for d in derivations:
        key = (d.topic, d.instance)
        source = by_key.get((d.source, d.source_instance))
        if key in by_key or key in used or source is None or not source.count:
            continue
        used[key] = d
        out.append(TopicInfo(d.topic, d.instance, source.count, source.rate_hz, source.schema,
                             source.source_topic or source.name))
    out.sort(key=lambda t: (t.name, t.instance))
    return out, used


def first_present(have: set[tuple[str, int]], *names: str, instance: int = 0) -> str | None:
    """The first of ``names`` the log has (at ``instance``)."""
    return next((n for n in names if (n, instance) in have), None)
